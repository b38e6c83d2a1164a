"""The runtime's interfaces to the world (frame sources, drives, weather, clock) and the backends that
need no model of the plant: the ``replay`` frame sources and weather, and the clocks.

The runtime talks only to these interfaces (``typing.Protocol``: any object with the methods fits),
never to a particular backend. The twin backends (``runtime.twin``, over ``sim``) and the hardware ones (``io``) implement
the same interfaces elsewhere.

Time is the sources' time: a frame carries its trigger's timestamp (timezone-aware, UTC) and the
runtime's clock follows it, so the same code runs in real time against cameras and faster than
real time against a twin or a recording:

- :class:`RealTimeClock`: the wall clock (``speed = 1`` against live sources);
- :class:`ScaledClock`: source time that runs ``speed`` times faster than the wall from a start time
  (a replay or the twin at ``speed = 1``, 60, ...);
- :class:`SourceClock`: as fast as the sources give data: time is the latest timestamp seen, and
  waiting for a time jumps to it (``speed = "max"``; also the clock of tests and offline replays).
"""

from __future__ import annotations

import csv
import datetime as _dt
import math
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Protocol, Sequence, runtime_checkable

import numpy as np

from cabletrack.exchange.observations import read_observations

__all__ = ["TICK_CAMERA", "Blobs", "Frame", "FrameSource", "DriveFeedback", "Drives", "WindReading", "Weather", "Clock",
           "RealTimeClock", "ScaledClock", "SourceClock", "make_clock", "ReplayObservations", "ReplayImages",
           "ReplayWeather", "replay_frames", "parse_utc"]


# --- data -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Blobs:
    """Detected blobs of one frame. uv: (k, 2) centres [px]; sigma_px: (k,) per-axis sigma [px] (NaN:
    unknown); ids: (k,) str LED ids ('' unknown) or None when the detector gives no identities."""

    uv: np.ndarray
    sigma_px: np.ndarray
    ids: np.ndarray | None = None


@dataclass(frozen=True)
class Frame:
    """One camera's frame of one trigger. camera: its name; frame_id: the trigger's number (the same
    across cameras for a hardware trigger); timestamp: timezone-aware, UTC; exposure_s: [s] (NaN:
    unknown); image: (h, w) or (h, w, c) pixels, or None; blobs: detected blobs, or None (image only)."""

    camera: str
    frame_id: int
    timestamp: _dt.datetime
    exposure_s: float = math.nan
    image: np.ndarray | None = None
    blobs: Blobs | None = None


# A tick: a Frame of this camera name, no image, no blobs. It carries only its timestamp: time has
# come to there. A GigE source sends one when no camera has sent anything for a while (silent
# cameras never stall the cycle); a twin sends one before each trigger's frames, so that the
# cycle's look-ahead (is the next frame past this period?) never makes a frame before the
# commands of the period moved the plant. The grouper lets time pass on it; nothing counts it.
TICK_CAMERA = ""


@dataclass(frozen=True)
class DriveFeedback:
    """What the drives report. time: when measured (timezone-aware); drum_angles_rad: (n_cables,)
    [rad]; tensions_n: (n_cables,) [N] where measured, else None; fault: '' or the drive's fault text."""

    time: _dt.datetime
    drum_angles_rad: np.ndarray
    tensions_n: np.ndarray | None = None
    fault: str = ""


@dataclass(frozen=True)
class WindReading:
    """time: timezone-aware; speed_m_s: [m/s]; direction_rad: where the wind comes from, east of
    north [rad] (NaN: unknown)."""

    time: _dt.datetime
    speed_m_s: float
    direction_rad: float = math.nan


# --- interfaces -------------------------------------------------------------------------------------

@runtime_checkable
class FrameSource(Protocol):
    """Frames of one or more cameras, in the order they arrive (not necessarily grouped nor sorted
    across cameras). ``cameras``: the names it delivers."""

    cameras: tuple[str, ...]

    def frames(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...


@runtime_checkable
class Drives(Protocol):
    """The winches: set-points out, measurements back. ``cables``: names, the order of the arrays."""

    cables: tuple[str, ...]

    def command(self, time: _dt.datetime, lengths_m: np.ndarray) -> None:
        """Send cable length set-points (n_cables,) [m] for ``time``."""

    def feedback(self) -> DriveFeedback | None:
        """The latest feedback (None before the first): the drives' health is its age and fault."""

    def close(self) -> None: ...


@runtime_checkable
class Weather(Protocol):
    def wind(self, time: _dt.datetime) -> WindReading | None:
        """The latest wind reading at or before ``time`` (None: no reading yet)."""


@runtime_checkable
class Clock(Protocol):
    def now(self) -> _dt.datetime:
        """The current time (timezone-aware, UTC)."""

    def sleep_until(self, t: _dt.datetime) -> None:
        """Return once the clock reads ``t`` or later."""


# --- clocks -----------------------------------------------------------------------------------------

def _aware(t: _dt.datetime, what: str) -> _dt.datetime:
    if not isinstance(t, _dt.datetime) or t.tzinfo is None:
        raise ValueError(f"{what} must be a timezone-aware datetime, got {t!r}")
    return t.astimezone(_dt.timezone.utc)


class RealTimeClock:
    """The wall clock in UTC (live sources). ``sleep_until`` sleeps on the wall clock."""

    def now(self) -> _dt.datetime:
        return _dt.datetime.now(_dt.timezone.utc)

    def sleep_until(self, t: _dt.datetime) -> None:
        t = _aware(t, "sleep_until's time")
        while (left := (t - self.now()).total_seconds()) > 0:
            _time.sleep(min(left, 1.0))  # re-read the wall clock: it may be stepped meanwhile


class ScaledClock:
    """Source time that starts at ``start`` and runs ``speed`` times faster than the wall (monotonic)
    clock: ``now = start + speed * (elapsed wall time)``. speed: > 0 [1]."""

    def __init__(self, start: _dt.datetime, speed: float = 1.0):
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a finite number > 0, got {speed!r}")
        self.start, self.speed = _aware(start, "start"), float(speed)
        self._m0 = _time.monotonic()

    def now(self) -> _dt.datetime:
        return self.start + _dt.timedelta(seconds=self.speed * (_time.monotonic() - self._m0))

    def restart(self) -> None:
        """Read ``start`` again from this instant: a run calls it when its start-up (building the
        backends, commissioning the drives) is over, so that the start-up is not run time."""
        self._m0 = _time.monotonic()

    def sleep_until(self, t: _dt.datetime) -> None:
        t = _aware(t, "sleep_until's time")
        while (left := (t - self.now()).total_seconds()) > 0:
            _time.sleep(left / self.speed)


class SourceClock:
    """As fast as the sources: the time is the latest one it was advanced to (never backwards), and
    ``sleep_until`` advances to its time at once. ``start``: the initial time."""

    def __init__(self, start: _dt.datetime):
        self._t = _aware(start, "start")

    def now(self) -> _dt.datetime:
        return self._t

    def advance_to(self, t: _dt.datetime) -> None:
        """Move the time to ``t`` if that is later (a source's timestamp; an earlier one is ignored)."""
        t = _aware(t, "advance_to's time")
        if t > self._t:
            self._t = t

    def advance_by(self, seconds: float) -> None:
        """Move the time forward by ``seconds`` [s] (>= 0)."""
        if not seconds >= 0:
            raise ValueError(f"a clock only moves forward, got {seconds!r} s")
        self._t = self._t + _dt.timedelta(seconds=seconds)

    def sleep_until(self, t: _dt.datetime) -> None:
        self.advance_to(t)


def make_clock(speed: float | str, start: _dt.datetime | None = None):
    """The clock of a run: ``speed = "max"`` gives a :class:`SourceClock` from ``start``; ``speed = 1``
    without ``start`` the :class:`RealTimeClock`; otherwise a :class:`ScaledClock` from ``start``."""
    if speed == "max":
        if start is None:
            raise ValueError("speed 'max' (as fast as the sources) needs the start time of the sources")
        return SourceClock(start)
    if start is None:
        if speed != 1:
            raise ValueError(f"speed {speed!r} needs a start time (the sources' first timestamp)")
        return RealTimeClock()
    return ScaledClock(start, speed)


# --- replay -----------------------------------------------------------------------------------------

def parse_utc(text: str, where: str) -> _dt.datetime:
    """An ISO-8601 time with its offset (``Z`` or ``+00:00`` ...) as a UTC datetime; a time without an
    offset is refused (``ValueError`` naming ``where``): a recording must say which clock it used."""
    try:
        t = _dt.datetime.fromisoformat(str(text).strip())
    except ValueError:
        raise ValueError(f"{where}: not an ISO-8601 time: {text!r}") from None
    if t.tzinfo is None:
        raise ValueError(f"{where}: time {text!r} has no UTC offset; write it as e.g. 2026-06-21T12:00:00Z")
    return t.astimezone(_dt.timezone.utc)


def _select(cameras: Sequence[str] | None, available: list[str], source: str) -> tuple[str, ...]:
    if cameras is None:
        return tuple(available)
    unknown = [c for c in cameras if c not in available]
    if unknown:
        raise ValueError(f"{source}: no frames of camera(s) {unknown}; it has {available}")
    return tuple(cameras)


class ReplayObservations:
    """Frames from an observations JSON Lines file (one line per trigger, DESIGN.md "Files that users
    exchange"): line k (0-based, blank lines skipped) is frame id k of every camera it names, with
    its ``time`` as the timestamp and its blobs; a camera absent from a line sent no frame for that
    trigger (an empty list is a frame with no blobs). Every line needs a time.

    path: the file; cameras: the cameras to deliver (default all that the file names, in the order
    first seen); exposure_s: the exposure to report (the file has none) [s].
    """

    def __init__(self, path, *, cameras: Sequence[str] | None = None, exposure_s: float = math.nan):
        self.path = Path(path)
        self._obs = read_observations(self.path)
        seen: dict[str, None] = {}
        self._times = []
        for k, o in enumerate(self._obs):
            if o.time is None:
                raise ValueError(f"{self.path}: frame {k} has no time; a replay needs the time of every frame")
            self._times.append(parse_utc(o.time, f"{self.path}: frame {k}"))
            seen.update(dict.fromkeys(o.uv))
        self.cameras = _select(cameras, list(seen), str(self.path))
        self.exposure_s = float(exposure_s)

    @property
    def start(self) -> _dt.datetime | None:
        """The first frame's time (None for an empty file)."""
        return min(self._times) if self._times else None

    def frames(self) -> Iterator[Frame]:
        for k, (o, t) in enumerate(zip(self._obs, self._times)):
            for name in self.cameras:
                if name not in o.uv:
                    continue
                uv = np.asarray(o.uv[name], float).reshape(-1, 2)
                sig = np.asarray(o.sigma_px.get(name, np.full(len(uv), np.nan)), float)
                ids = o.ids.get(name)
                yield Frame(name, k, t, self.exposure_s, blobs=Blobs(uv, sig, None if ids is None else np.asarray(ids)))

    def close(self) -> None:
        pass


class ReplayImages:
    """Frames from a folder of images and a timestamps file in it (CSV with the header
    ``camera,frame_id,time_utc,file`` and optionally ``exposure_s``; ``file`` relative to the folder).
    Frames are delivered in time order (then frame id, then the order of ``cameras``), each image
    read when its frame is delivered (``cv2.imread``, unchanged depth).

    folder: the recording; timestamps: the file's name in it; cameras: to deliver (default all, in
    the order first seen).
    """

    REQUIRED = ("camera", "frame_id", "time_utc", "file")

    def __init__(self, folder, *, timestamps: str = "timestamps.csv", cameras: Sequence[str] | None = None):
        self.folder = Path(folder)
        ts = self.folder / timestamps
        if not ts.is_file():
            raise ValueError(f"{self.folder}: no timestamps file {timestamps!r} (CSV with the header "
                             f"{','.join(self.REQUIRED)}[,exposure_s])")
        with open(ts, newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            missing = [c for c in self.REQUIRED if c not in (reader.fieldnames or [])]
            if missing:
                raise ValueError(f"{ts}: missing column(s) {missing}; the header must have {','.join(self.REQUIRED)}"
                                 f"[,exposure_s], got {reader.fieldnames}")
            rows = []
            for line, r in enumerate(reader, start=2):
                where = f"{ts}, line {line}"
                try:
                    fid = int(r["frame_id"])
                    exp = float(r["exposure_s"]) if r.get("exposure_s") not in (None, "") else math.nan
                except ValueError:
                    raise ValueError(f"{where}: frame_id must be an integer and exposure_s a number [s], got "
                                     f"{r['frame_id']!r}, {r.get('exposure_s')!r}") from None
                file = self.folder / r["file"]
                if not file.is_file():
                    raise ValueError(f"{where}: image {r['file']!r} not found in {self.folder}")
                rows.append((parse_utc(r["time_utc"], where), fid, r["camera"], exp, file))
        self.cameras = _select(cameras, list(dict.fromkeys(r[2] for r in rows)), str(ts))
        order = {c: i for i, c in enumerate(self.cameras)}
        self._rows = sorted((r for r in rows if r[2] in order), key=lambda r: (r[0], r[1], order[r[2]]))

    @property
    def start(self) -> _dt.datetime | None:
        return self._rows[0][0] if self._rows else None

    def frames(self) -> Iterator[Frame]:
        import cv2

        for t, fid, cam, exp, file in self._rows:
            img = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise ValueError(f"{file}: not an image that OpenCV reads")
            yield Frame(cam, fid, t, exp, image=img)

    def close(self) -> None:
        pass


def replay_frames(path, *, cameras: Sequence[str] | None = None, timestamps: str = "timestamps.csv"):
    """The replay frame source of ``path``: a folder of images (:class:`ReplayImages`) or an
    observations JSON Lines file (:class:`ReplayObservations`)."""
    p = Path(path)
    if p.is_dir():
        return ReplayImages(p, timestamps=timestamps, cameras=cameras)
    if p.is_file():
        return ReplayObservations(p, cameras=cameras)
    raise ValueError(f"no recording {str(path)!r}: neither a folder of images nor an observations file")


class ReplayWeather:
    """Wind readings from a CSV file with the header ``time_utc,speed_m_s`` and optionally
    ``direction_deg`` (where the wind comes from, east of north [deg]); ``wind(t)`` gives the latest
    reading at or before ``t``."""

    def __init__(self, path):
        self.path = Path(path)
        with open(self.path, newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            if not {"time_utc", "speed_m_s"} <= set(reader.fieldnames or []):
                raise ValueError(f"{self.path}: the header must have time_utc,speed_m_s[,direction_deg], "
                                 f"got {reader.fieldnames}")
            out = []
            for line, r in enumerate(reader, start=2):
                where = f"{self.path}, line {line}"
                try:
                    v = float(r["speed_m_s"])
                    d = math.radians(float(r["direction_deg"])) if r.get("direction_deg") not in (None, "") else math.nan
                except ValueError:
                    raise ValueError(f"{where}: speed_m_s and direction_deg must be numbers, got "
                                     f"{r['speed_m_s']!r}, {r.get('direction_deg')!r}") from None
                if not (math.isfinite(v) and v >= 0):
                    raise ValueError(f"{where}: speed_m_s must be >= 0 [m/s], got {v}")
                out.append(WindReading(parse_utc(r["time_utc"], where), v, d))
        self._readings = sorted(out, key=lambda w: w.time)
        self._times = np.array([w.time.timestamp() for w in self._readings])

    def wind(self, time: _dt.datetime) -> WindReading | None:
        k = int(np.searchsorted(self._times, _aware(time, "time").timestamp(), side="right")) - 1
        return self._readings[k] if k >= 0 else None

"""Watchdogs: each watches one stream and gives a health flag (:class:`~cabletrack.runtime.states.Health`)
with its reason and the action the state machine takes while it is raised.

============  ==========================================================  ======
watchdog      raised when                                                 action
============  ==========================================================  ======
camera        no frame for ``missing_frames`` frame periods                HOLD
pose          no valid pose for ``timeout_s``                              STOW
drives        no feedback for ``timeout_s``, or a drive reports a fault    ESTOP
cycle         the last cycle took longer than the control period           HOLD
wind          wind above the design wind (until calm: below                STOW
              ``resume_fraction`` of it for ``calm_s``), or no reading
              for ``timeout_s``
============  ==========================================================  ======

Time is the clock's (:class:`~cabletrack.runtime.backends.Clock`), which follows the sources'
timestamps; the watchdogs never read the wall clock, so a replay runs them faster than real time.
Every watchdog counts from its start (the clock's time when it is made): a stream that never
starts is raised after the same time as one that stops.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass
from typing import Iterable

from .backends import Clock, DriveFeedback, WindReading
from .states import Action, Health

__all__ = ["CameraWatchdog", "PoseWatchdog", "DriveWatchdog", "CycleWatchdog", "WindWatchdog", "WatchdogConfig",
           "Watchdogs"]


def _positive(name: str, v: float) -> float:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return float(v)


def _age(now: _dt.datetime, t: _dt.datetime) -> float:
    return (now - t).total_seconds()


class CameraWatchdog:
    """One camera: raised when no frame came for ``missing_frames`` frame periods of ``frame_period_s`` [s]."""

    def __init__(self, name: str, start: _dt.datetime, *, frame_period_s: float, missing_frames: int = 3):
        if not (isinstance(missing_frames, int) and missing_frames >= 1):
            raise ValueError(f"missing_frames must be an integer >= 1, got {missing_frames!r}")
        self.name, self.limit_s = name, missing_frames * _positive("frame_period_s", frame_period_s)
        self.missing_frames, self.frame_period_s = missing_frames, float(frame_period_s)
        self.last, self.started = None, start

    def frame(self, timestamp: _dt.datetime) -> None:
        """A frame of this camera arrived, taken at ``timestamp``."""
        if self.last is None or timestamp > self.last:
            self.last = timestamp

    def health(self, now: _dt.datetime) -> Health:
        since = self.last or self.started
        age = _age(now, since)
        ok = age <= self.limit_s + 1e-9
        what = "no frame yet" if self.last is None else "no frame"
        return Health(f"camera {self.name}", ok, Action.HOLD, "" if ok else
                      f"{what} for {age:.3g} s ({self.missing_frames} frame periods of {self.frame_period_s:g} s)")


class PoseWatchdog:
    """Raised when no valid pose came for ``timeout_s`` [s] (one invalid pose is the state machine's
    HOLD; this is the loss that stows)."""

    def __init__(self, start: _dt.datetime, *, timeout_s: float):
        self.timeout_s = _positive("pose timeout_s", timeout_s)
        self.last_valid, self.started, self.last_reason = None, start, ""

    def pose(self, timestamp: _dt.datetime, valid: bool, reason: str = "") -> None:
        if valid:
            if self.last_valid is None or timestamp > self.last_valid:
                self.last_valid = timestamp
        else:
            self.last_reason = reason

    def health(self, now: _dt.datetime) -> Health:
        age = _age(now, self.last_valid or self.started)
        ok = age <= self.timeout_s
        why = f" (last: {self.last_reason})" if self.last_reason else ""
        return Health("pose", ok, Action.STOW, "" if ok else
                      f"no valid pose for {age:.3g} s (limit {self.timeout_s:g} s){why}")


class DriveWatchdog:
    """Raised when no feedback came for ``timeout_s`` [s], or the last feedback reports a fault."""

    def __init__(self, start: _dt.datetime, *, timeout_s: float):
        self.timeout_s = _positive("drive timeout_s", timeout_s)
        self.last: DriveFeedback | None = None
        self.started = start

    def feedback(self, fb: DriveFeedback) -> None:
        if self.last is None or fb.time >= self.last.time:
            self.last = fb

    def health(self, now: _dt.datetime) -> Health:
        if self.last is not None and self.last.fault:
            return Health("drives", False, Action.ESTOP, f"drive fault: {self.last.fault}")
        age = _age(now, self.last.time if self.last else self.started)
        ok = age <= self.timeout_s
        return Health("drives", ok, Action.ESTOP, "" if ok else
                      f"no feedback for {age:.3g} s (limit {self.timeout_s:g} s)")


class CycleWatchdog:
    """Raised while the last cycle took longer than ``period_s`` [s] on the clock (an as-fast-as-sources
    clock does not move during a cycle, so it never overruns)."""

    def __init__(self, *, period_s: float):
        self.period_s = _positive("control period_s", period_s)
        self.last_s: float | None = None

    def cycle(self, start: _dt.datetime, end: _dt.datetime) -> None:
        self.last_s = _age(end, start)

    def health(self, now: _dt.datetime) -> Health:
        ok = self.last_s is None or self.last_s <= self.period_s
        return Health("cycle", ok, Action.HOLD, "" if ok else
                      f"the cycle took {self.last_s:.3g} s, longer than the control period {self.period_s:g} s")


class WindWatchdog:
    """Raised when the wind exceeds ``design_wind_m_s`` [m/s], and kept raised until the wind has been
    at or below ``resume_fraction`` of it for ``calm_s`` [s] (the hysteresis that keeps a gusty day
    from cycling the receiver); raised too when no reading came for ``timeout_s`` [s]."""

    def __init__(self, start: _dt.datetime, *, design_wind_m_s: float, resume_fraction: float = 0.8,
                 calm_s: float = 600.0, timeout_s: float = 60.0):
        self.design = _positive("design_wind_m_s", design_wind_m_s)
        if not 0 < resume_fraction <= 1:
            raise ValueError(f"resume_fraction must be in (0, 1], got {resume_fraction!r}")
        self.resume_m_s = resume_fraction * self.design
        if not (math.isfinite(calm_s) and calm_s >= 0):
            raise ValueError(f"calm_s must be a finite number >= 0, got {calm_s!r}")
        self.calm_s = float(calm_s)
        self.timeout_s = _positive("weather timeout_s", timeout_s)
        self.started, self.last = start, None
        self.gust: float | None = None  # the highest speed of the gust being sat out [m/s]
        self.calm_since: _dt.datetime | None = None

    def wind(self, r: WindReading) -> None:
        if self.last is not None and r.time < self.last.time:
            return  # an old reading arriving late changes nothing
        self.last = r
        v = r.speed_m_s
        if not v <= self.design:  # NaN (a broken anemometer) counts as a gust
            self.gust = v if self.gust is None or not v <= self.gust else self.gust
            self.calm_since = None
        elif self.gust is not None:
            if v <= self.resume_m_s:
                self.calm_since = self.calm_since or r.time
                if _age(r.time, self.calm_since) >= self.calm_s:
                    self.gust, self.calm_since = None, None
            else:
                self.calm_since = None

    def health(self, now: _dt.datetime) -> Health:
        age = _age(now, self.last.time if self.last else self.started)
        if age > self.timeout_s:
            return Health("wind", False, Action.STOW, f"no wind reading for {age:.3g} s (limit {self.timeout_s:g} s)")
        if self.gust is None:
            return Health("wind", True, Action.STOW)
        calm = 0.0 if self.calm_since is None else _age(self.last.time, self.calm_since)
        what = ("a wind reading that is not a number" if math.isnan(self.gust) else
                f"wind {self.gust:.3g} m/s above the design wind {self.design:g} m/s")
        return Health("wind", False, Action.STOW,
                      f"{what}; calm (<= "
                      f"{self.resume_m_s:.3g} m/s) for {calm:.3g} of the {self.calm_s:g} s needed")


@dataclass(frozen=True)
class WatchdogConfig:
    """frame_period_s, control_period_s [s]; camera_missing_frames [1]; pose_timeout_s,
    drive_timeout_s, weather_timeout_s [s]; design_wind_m_s [m/s]; wind_resume_fraction [1]; calm_s [s]."""

    frame_period_s: float
    control_period_s: float
    design_wind_m_s: float
    camera_missing_frames: int = 3
    pose_timeout_s: float = 30.0
    drive_timeout_s: float = 1.0
    weather_timeout_s: float = 60.0
    wind_resume_fraction: float = 0.8
    calm_s: float = 600.0


class Watchdogs:
    """All the watchdogs of a run, on one clock. cameras: the camera names; drives, weather: whether
    the run has them (a measuring-only run has no drive watchdog). Feed them as data arrives;
    :meth:`health` gives every flag at the clock's time."""

    def __init__(self, config: WatchdogConfig, clock: Clock, cameras: Iterable[str], *, drives: bool = True,
                 weather: bool = True):
        self.config, self.clock = config, clock
        t0 = clock.now()
        self.cameras = {c: CameraWatchdog(c, t0, frame_period_s=config.frame_period_s,
                                          missing_frames=config.camera_missing_frames) for c in cameras}
        self.pose_dog = PoseWatchdog(t0, timeout_s=config.pose_timeout_s)
        self.drive_dog = DriveWatchdog(t0, timeout_s=config.drive_timeout_s) if drives else None
        self.cycle_dog = CycleWatchdog(period_s=config.control_period_s)
        self.wind_dog = WindWatchdog(t0, design_wind_m_s=config.design_wind_m_s,
                                     resume_fraction=config.wind_resume_fraction, calm_s=config.calm_s,
                                     timeout_s=config.weather_timeout_s) if weather else None

    def frame(self, camera: str, timestamp: _dt.datetime) -> None:
        try:
            self.cameras[camera].frame(timestamp)
        except KeyError:
            raise ValueError(f"unknown camera {camera!r}; watched: {sorted(self.cameras)}") from None

    def pose(self, timestamp: _dt.datetime, valid: bool, reason: str = "") -> None:
        self.pose_dog.pose(timestamp, valid, reason)

    def drive_feedback(self, fb: DriveFeedback) -> None:
        if self.drive_dog is not None:
            self.drive_dog.feedback(fb)

    def cycle(self, start: _dt.datetime, end: _dt.datetime) -> None:
        self.cycle_dog.cycle(start, end)

    def wind(self, r: WindReading) -> None:
        if self.wind_dog is not None:
            self.wind_dog.wind(r)

    def health(self, now: _dt.datetime | None = None) -> tuple[Health, ...]:
        """Every flag at ``now`` (default the clock's time): cameras (in their order), pose, drives,
        cycle, wind. The cycle passes its own time, the time it read the streams up to: a slow
        stage on a scaled clock is the cycle watchdog's to report, not the cameras'."""
        now = self.clock.now() if now is None else now
        dogs = [*self.cameras.values(), self.pose_dog, self.drive_dog, self.cycle_dog, self.wind_dog]
        return tuple(d.health(now) for d in dogs if d is not None)

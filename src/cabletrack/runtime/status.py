"""The running service's latest state, for the front ends that watch it (OPC UA, the web page).

The cycle :meth:`StatusBoard.publish`es one :class:`Snapshot` per control period, with that cycle's
events, after its telemetry row is written (so what a front end shows is what the database holds);
the front ends read :meth:`StatusBoard.latest`, wait for the next one (:meth:`StatusBoard.wait_newer`,
from a thread; an asyncio front end runs it in an executor) and page through the recent events
(:meth:`StatusBoard.events_since`). Frame views (a small image of a camera's latest frame with its
detected and predicted LEDs) are put by whoever has the frame and read by the page's thumbnails.

Everything here is plain data (numbers, strings, lists): :meth:`Snapshot.to_dict` is JSON as it stands.
"""

from __future__ import annotations

import datetime as _dt
import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .states import Event, Health

__all__ = ["CameraStatus", "Snapshot", "FrameView", "StatusBoard", "event_dict"]

EVENTS_KEPT = 1000  # the recent events a front end can page through (the telemetry has them all)


def _list(a):
    return None if a is None else np.asarray(a, float).tolist()


def _iso(t: _dt.datetime | None) -> str | None:
    return None if t is None else t.isoformat()


@dataclass(frozen=True)
class CameraStatus:
    """One camera as the cycle saw it. frames: received since the start; last_frame: its timestamp;
    frame_rate_hz: measured over the last control period (NaN: unknown); n_blobs: in its latest
    frame (-1: not detected yet); ok/reason: its watchdog's verdict."""

    name: str
    frames: int = 0
    last_frame: _dt.datetime | None = None
    frame_rate_hz: float = float("nan")
    n_blobs: int = -1
    ok: bool = True
    reason: str = ""

    def to_dict(self) -> dict:
        return {"name": self.name, "frames": self.frames, "last_frame": _iso(self.last_frame),
                "frame_rate_hz": None if not np.isfinite(self.frame_rate_hz) else float(self.frame_rate_hz),
                "n_blobs": self.n_blobs, "ok": self.ok, "reason": self.reason}


@dataclass(frozen=True)
class Snapshot:
    """One control cycle as the service saw it (the telemetry row, and what it was judged against).

    cycle: the telemetry cycle number; time: the cycle's (source) time; state / state_reason /
    state_since: the state machine's state, why it was entered and when; target_T_W_R (4, 4) [m];
    measured_T_W_R (4, 4) or None; measured_valid; covariance (6, 6) or None (rotation [rad] then
    position [m], the pose solver's order); position_error_m / axis_error_rad: measured against the
    target (None without a valid measurement); true_T_W_R (4, 4) or None (a twin only) and the
    true errors; commands_m (n_cables,) or None; drum_angles_rad, tensions_n (n_cables,) or None;
    tension_bounds_n: (min, max) [N]; wind_m_s / wind_direction_deg (the direction it blows from)
    or None; latency_s: per stage [s]; health: every watchdog's verdict; cameras: per camera."""

    cycle: int
    time: _dt.datetime
    state: str
    state_reason: str = ""
    state_since: _dt.datetime | None = None
    target_T_W_R: np.ndarray | None = None
    measured_T_W_R: np.ndarray | None = None
    measured_valid: bool = False
    covariance: np.ndarray | None = None
    position_error_m: float | None = None
    axis_error_rad: float | None = None
    true_T_W_R: np.ndarray | None = None
    true_position_error_m: float | None = None
    true_axis_error_rad: float | None = None
    commands_m: np.ndarray | None = None
    drum_angles_rad: np.ndarray | None = None
    tensions_n: np.ndarray | None = None
    tension_bounds_n: tuple[float, float] | None = None
    wind_m_s: float | None = None
    wind_direction_deg: float | None = None
    latency_s: dict = field(default_factory=dict)
    health: tuple[Health, ...] = ()
    cameras: tuple[CameraStatus, ...] = ()

    @property
    def position_sigma_m(self) -> float | None:
        """The measured position's 1-sigma radius, sqrt(trace) of its 3x3 block [m] (None: no covariance)."""
        if self.covariance is None or not self.measured_valid:
            return None
        v = float(np.sqrt(np.trace(np.asarray(self.covariance)[3:, 3:])))
        return v if np.isfinite(v) else None

    def to_dict(self) -> dict:
        return {
            "cycle": self.cycle, "time": _iso(self.time), "state": self.state, "state_reason": self.state_reason,
            "state_since": _iso(self.state_since), "target_T_W_R": _list(self.target_T_W_R),
            "measured_T_W_R": _list(self.measured_T_W_R), "measured_valid": self.measured_valid,
            "covariance": _list(self.covariance), "position_sigma_m": self.position_sigma_m,
            "position_error_m": self.position_error_m, "axis_error_rad": self.axis_error_rad,
            "true_T_W_R": _list(self.true_T_W_R), "true_position_error_m": self.true_position_error_m,
            "true_axis_error_rad": self.true_axis_error_rad, "commands_m": _list(self.commands_m),
            "drum_angles_rad": _list(self.drum_angles_rad), "tensions_n": _list(self.tensions_n),
            "tension_bounds_n": None if self.tension_bounds_n is None else list(self.tension_bounds_n),
            "wind_m_s": self.wind_m_s, "wind_direction_deg": self.wind_direction_deg,
            "latency_s": dict(self.latency_s),
            "health": [{"name": h.name, "ok": h.ok, "action": h.action.value, "reason": h.reason} for h in self.health],
            "cameras": [c.to_dict() for c in self.cameras],
        }


def event_dict(event_id: int, ev: Event) -> dict:
    return {"id": event_id, "time": _iso(ev.time), "kind": ev.kind, "from_state": ev.from_state,
            "to_state": ev.to_state, "reason": ev.reason}


@dataclass(frozen=True)
class FrameView:
    """A camera's latest frame for a thumbnail. image: (h, w) uint8, already reduced [DN];
    scale: thumbnail pixels per sensor pixel [1]; detected_uv / predicted_uv: (n, 2) in sensor
    pixels [px]; time: the frame's timestamp."""

    camera: str
    image: np.ndarray
    scale: float
    detected_uv: np.ndarray
    predicted_uv: np.ndarray
    time: _dt.datetime | None = None


class StatusBoard:
    """The latest snapshot, the recent events and the cameras' frame views, shared between threads."""

    def __init__(self, events_kept: int = EVENTS_KEPT) -> None:
        self._cond = threading.Condition()
        self._snapshot: Snapshot | None = None
        self._version = 0
        self._events: deque[tuple[int, Event]] = deque(maxlen=events_kept)
        self._next_event = 1
        self._views: dict[str, FrameView] = {}

    # --- the cycle's side -------------------------------------------------------------------
    def publish(self, snapshot: Snapshot, events=()) -> int:
        """Make ``snapshot`` the latest, append its events; wakes every waiter. Returns the version."""
        with self._cond:
            for ev in events:
                self._events.append((self._next_event, ev))
                self._next_event += 1
            self._snapshot = snapshot
            self._version += 1
            self._cond.notify_all()
            return self._version

    def put_view(self, view: FrameView) -> None:
        with self._cond:
            self._views[view.camera] = view

    # --- the front ends' side ---------------------------------------------------------------
    @property
    def version(self) -> int:
        return self._version

    def latest(self) -> Snapshot | None:
        with self._cond:
            return self._snapshot

    def wait_newer(self, version: int, timeout_s: float) -> tuple[int, Snapshot | None]:
        """Wait until a snapshot newer than ``version`` is published or ``timeout_s`` passes; returns
        (the current version, the latest snapshot)."""
        with self._cond:
            self._cond.wait_for(lambda: self._version > version, timeout=timeout_s)
            return self._version, self._snapshot

    def events_since(self, event_id: int = 0, limit: int = EVENTS_KEPT) -> list[tuple[int, Event]]:
        """The kept events with an id above ``event_id``, oldest first, at most ``limit``."""
        with self._cond:
            out = [(i, e) for i, e in self._events if i > event_id]
        return out[:limit]

    def view(self, camera: str) -> FrameView | None:
        with self._cond:
            return self._views.get(camera)

    def views(self) -> dict[str, FrameView]:
        with self._cond:
            return dict(self._views)

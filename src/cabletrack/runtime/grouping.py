"""Frame sets: the frames of one trigger, grouped across cameras, without letting a late or missing
camera stall the cycle.

Frames are grouped by frame id (a hardware trigger numbers the frames the same in every camera) or,
for free-running cameras, by timestamp: a frame joins the open set whose reference time (its first
frame's timestamp) is within ``tolerance_s``, nearest first, or opens a new one. A set is released

- ``complete``: when every camera has its frame in it;
- ``superseded``: when a newer set is released first (the cycle wants the newest: a set that a
  camera skipped is not waited for once that camera has moved on);
- ``deadline``: when ``deadline_s`` has passed on the clock since it was opened;
- ``overflow``: when more than ``max_open`` sets are open (the oldest goes);
- ``flush``: at the end of the stream (:meth:`FrameGrouper.flush`);

always in order, oldest first, each naming its missing cameras. A frame that belongs to a set
already released (older than, or within the tolerance of, the last released one) is dropped and
counted as ``late``; a second frame of a camera for one set is dropped as ``duplicate``; a frame
of a camera not in the list as ``unknown camera``; a tick (``backends.TICK_CAMERA``) only lets time pass.

Time: ``now`` is the run's clock (the frames' timestamps in a replay), taken as non-decreasing: a
clock that steps back does not hold sets open, one that jumps forward releases those that waited.
A camera whose own timestamps (or frame ids) step back is dropped as late until it passes its old
values; its camera watchdog then raises the flag (HOLD) while the other cameras go on.
"""

from __future__ import annotations

import datetime as _dt
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable, Literal

from .backends import TICK_CAMERA, Frame

__all__ = ["FrameSet", "FrameGrouper"]


@dataclass(frozen=True)
class FrameSet:
    """The frames of one trigger. key: the frame id, or the reference timestamp (timestamp mode);
    time: the earliest timestamp of its frames; frames: camera -> frame, in the grouper's camera
    order; missing: the cameras without a frame; reason: why it was released (module docstring)."""

    key: int | _dt.datetime
    time: _dt.datetime
    frames: dict[str, Frame]
    missing: tuple[str, ...]
    reason: str

    @property
    def complete(self) -> bool:
        return not self.missing


@dataclass
class _Open:
    key: int | _dt.datetime
    opened: _dt.datetime
    frames: dict[str, Frame] = field(default_factory=dict)


class FrameGrouper:
    """Groups frames into :class:`FrameSet` s (rules in the module docstring).

    cameras: the names expected in every set; by: ``"frame_id"`` or ``"timestamp"``; tolerance_s:
    the largest spread of one trigger's timestamps (timestamp mode; less than half the frame period,
    or two triggers would merge) [s]; deadline_s: how long a set
    waits for its cameras [s]; max_open: the most sets open at once. ``dropped`` counts the frames
    dropped by reason, ``dropped_by_camera`` by camera.
    """

    def __init__(self, cameras: Iterable[str], *, by: Literal["frame_id", "timestamp"] = "frame_id",
                 tolerance_s: float = 0.0, deadline_s: float, max_open: int = 64):
        self.cameras = tuple(cameras)
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras must be a non-empty list of unique names, got {list(self.cameras)}")
        if by not in ("frame_id", "timestamp"):
            raise ValueError(f"by must be 'frame_id' or 'timestamp', got {by!r}")
        if not tolerance_s >= 0 or (by == "timestamp" and not tolerance_s > 0):
            raise ValueError(f"tolerance_s must be > 0 when grouping by timestamp (>= 0 otherwise) [s], got {tolerance_s!r}")
        if not deadline_s > 0:
            raise ValueError(f"deadline_s must be > 0 [s], got {deadline_s!r}")
        if not (isinstance(max_open, int) and max_open >= 1):
            raise ValueError(f"max_open must be an integer >= 1, got {max_open!r}")
        self.by, self.max_open = by, max_open
        self.tolerance = _dt.timedelta(seconds=tolerance_s)
        self.deadline = _dt.timedelta(seconds=deadline_s)
        self._open: dict = {}  # key -> _Open
        self._last = None  # the key of the last released set
        self._now: _dt.datetime | None = None
        self.dropped: Counter = Counter()
        self.dropped_by_camera: Counter = Counter()
        self.released = 0

    @property
    def open_sets(self) -> int:
        return len(self._open)

    def _tick(self, now: _dt.datetime) -> _dt.datetime:
        if self._now is None or now > self._now:
            self._now = now
        return self._now

    def _drop(self, frame: Frame, why: str) -> None:
        self.dropped[why] += 1
        self.dropped_by_camera[frame.camera] += 1

    def _release_through(self, key, reason: str) -> list[FrameSet]:
        out = []
        for k in sorted(k for k in self._open if k <= key):
            o = self._open.pop(k)
            frames = {c: o.frames[c] for c in self.cameras if c in o.frames}
            missing = tuple(c for c in self.cameras if c not in o.frames)
            why = "complete" if not missing else (
                "superseded" if reason == "complete" and k != key else reason)
            out.append(FrameSet(k, min(f.timestamp for f in frames.values()), frames, missing, why))
            self._last = k if self._last is None or k > self._last else self._last
        self.released += len(out)
        return out

    def release_due(self, now: _dt.datetime) -> list[FrameSet]:
        """Release the sets whose deadline has passed at ``now`` (and the older ones), oldest first."""
        now = self._tick(now)
        due = [k for k, o in self._open.items() if now - o.opened >= self.deadline]
        return self._release_through(max(due), "deadline") if due else []

    def _slot(self, frame: Frame):
        """The key of the set the frame belongs to (None: late), and whether that set is open."""
        if self.by == "frame_id":
            key = int(frame.frame_id)
            late = self._last is not None and key <= self._last
            return (None if late else key), key in self._open
        t = frame.timestamp
        if self._last is not None and t <= self._last + self.tolerance:
            return None, False
        near = [k for k in self._open if abs(t - k) <= self.tolerance]
        if not near:
            return t, False
        free = [k for k in near if frame.camera not in self._open[k].frames]
        return min(free or near, key=lambda k: abs(t - k)), True

    def add(self, frame: Frame, now: _dt.datetime | None = None) -> list[FrameSet]:
        """Add one frame (``now``: the clock's time, default the frame's timestamp); returns the sets
        released by it (deadlines passed by ``now`` first), oldest first."""
        out = self.release_due(frame.timestamp if now is None else now)
        if frame.camera == TICK_CAMERA:  # time has come to here, nothing else (backends.TICK_CAMERA)
            return out
        if frame.camera not in self.cameras:
            self._drop(frame, "unknown camera")
            return out
        key, is_open = self._slot(frame)
        if key is None:
            self._drop(frame, "late")
            return out
        if not is_open:
            self._open[key] = _Open(key, self._now)
        o = self._open[key]
        if frame.camera in o.frames:
            self._drop(frame, "duplicate")
            return out
        o.frames[frame.camera] = frame
        if len(o.frames) == len(self.cameras):
            out += self._release_through(key, "complete")
        elif len(self._open) > self.max_open:
            out += self._release_through(min(self._open), "overflow")
        return out

    def flush(self) -> list[FrameSet]:
        """Release every open set (the end of a stream), oldest first."""
        return self._release_through(max(self._open), "flush") if self._open else []

"""LED detection in worker processes: frames with an image become frames with blobs.

:class:`DetectingSource` wraps any ``FrameSource`` (the twin's rendered frames, GigE Vision cameras,
a replay of images) and is one itself: each frame that carries an image and no blobs goes to a pool
of worker processes (``vision.detect_leds``, the detector of ``cabletrack.vision``), and the frame is
delivered with its :class:`~cabletrack.runtime.backends.Blobs` once its detection is done, in the
order the detections finish: one slow frame never holds back another camera's. Frames that already
carry blobs (fast mode) pass through. At most ``max_in_flight`` frames are in the pool at once (the
source is not read further until one is done, for at most ``wait_s``: then the oldest is given up
as ``timeouts``, and delivered blob-less, an image the cycle cannot measure).

A frame of a readout window (ROI) is a :class:`WindowFrame`: its image is the window and
``origin_px`` the window's top-left pixel in the full frame; the blobs are in full-frame pixels.

Per-frame latency (submission to the result's arrival, the worker's queueing included) [s]: the cycle reads the
frames it took since its last call with :meth:`DetectingSource.take_latency` (``detection``: the
slowest of them; ``detection_p50``: their median) into its latency row.

Worker processes are started with ``spawn`` (never ``fork``: a GigE Vision client has GLib threads
running, which a forked child must not inherit).
"""

from __future__ import annotations

import concurrent.futures as _cf
import multiprocessing as _mp
import time as _time
from collections import deque
from dataclasses import dataclass, replace
from typing import Iterator

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .backends import Blobs, Frame

__all__ = ["Detection", "WindowFrame", "detect_blobs", "DetectingSource"]


class Detection(BaseModel):
    """``[detection]`` of run.toml: the worker pool of the LED detection."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    workers: int = Field(2, ge=1, le=64, description="Worker processes for the LED detection.")
    max_in_flight: int = Field(16, ge=1, le=1024, description="Frames in the pool at most.")
    wait_s: float = Field(5.0, gt=0, description="Longest wait for a detection before giving it up. [s]")
    sigma_floor_px: float = Field(0.5, ge=0, description="Least centroid sigma the pose is told. [px]")


@dataclass(frozen=True)
class WindowFrame(Frame):
    """A frame of a readout window: ``image`` is the window, ``origin_px`` = (x0, y0) its top-left
    pixel in the full frame [px]; ``full_shape`` = (H, W) of the full frame [px] (0: unknown)."""

    origin_px: tuple[int, int] = (0, 0)
    full_shape: tuple[int, int] = (0, 0)


def detect_blobs(image: np.ndarray, origin_px=(0, 0), sigma_floor_px: float = 0.0) -> tuple[Blobs, float]:
    """The blobs of one image (``vision.detect_leds``, its default settings), in the pixels of the
    full frame (a window's ``origin_px`` (x0, y0) added), each sigma at least ``sigma_floor_px``
    [px], and the detector's own time [s]. image: (h, w) uint8 | uint16 [DN]. Runs in a worker
    process (a top-level function: picklable)."""
    from cabletrack.vision import detect_leds

    t0 = _time.perf_counter()
    d = detect_leds(image)
    uv = np.column_stack([d.x + origin_px[0], d.y + origin_px[1]]).reshape(-1, 2)
    # the detector's sigma is the pixel noise only; the pose must also allow for the calibration's
    # reprojection error (sim.sensor's image mode floors it the same way)
    return Blobs(uv, np.maximum(np.asarray(d.sigma_px, float), sigma_floor_px)), _time.perf_counter() - t0


def _warm() -> int:
    """Import the detector in a worker (its first frame would pay for it otherwise)."""
    import cabletrack.vision  # noqa: F401

    return 0


class DetectingSource:
    """A FrameSource whose frames carry blobs: see the module docstring.

    source: the FrameSource wrapped (closed with this one); workers: worker processes [1];
    max_in_flight: frames in the pool at most [1]; wait_s: longest wait for one detection [s];
    sigma_floor_px: the least centroid sigma given to the pose [px].
    Counters: ``detected``, ``passed`` (had blobs), ``timeouts``, ``failed`` (the detector raised:
    the frame is delivered blob-less), ``errors`` (their messages, the last 10)."""

    def __init__(self, source, *, workers: int = 2, max_in_flight: int = 16, wait_s: float = 5.0,
                 sigma_floor_px: float = 0.5):
        if int(workers) < 1 or int(max_in_flight) < 1 or not wait_s > 0:
            raise ValueError(f"detection: workers and max_in_flight must be >= 1 and wait_s > 0, got "
                             f"{workers}, {max_in_flight}, {wait_s}")
        self.source, self.cameras = source, tuple(source.cameras)
        self.max_in_flight, self.wait_s, self.sigma_floor_px = int(max_in_flight), float(wait_s), float(sigma_floor_px)
        self._pool = _cf.ProcessPoolExecutor(int(workers), mp_context=_mp.get_context("spawn"))
        for f in [self._pool.submit(_warm) for _ in range(int(workers))]:
            f.result()
        self._latency: list[float] = []
        self.detected = self.passed = self.timeouts = self.failed = 0
        self.errors: deque[str] = deque(maxlen=10)

    @classmethod
    def from_config(cls, source, cfg: Detection):
        return cls(source, workers=cfg.workers, max_in_flight=cfg.max_in_flight, wait_s=cfg.wait_s,
                   sigma_floor_px=cfg.sigma_floor_px)

    def take_latency(self) -> dict[str, float]:
        """{'detection': the slowest, 'detection_p50': the median per-frame latency [s]} of the frames
        delivered since the last call ({} when none was detected)."""
        lat, self._latency = self._latency, []
        return {"detection": max(lat), "detection_p50": float(np.median(lat))} if lat else {}

    def _submit(self, frame: Frame, origin) -> tuple:
        t0 = _time.perf_counter()  # before the submit: a fast worker may finish before submit returns
        fut = self._pool.submit(detect_blobs, frame.image, origin, self.sigma_floor_px)
        done: list[float] = []
        fut.add_done_callback(lambda _f: done.append(_time.perf_counter()))  # when it finished, not when read
        return fut, frame, t0, done

    def _result(self, fut, frame: Frame, t0: float, done: list) -> Frame:
        try:
            blobs, _ = fut.result(timeout=0)
        except Exception as err:  # a frame the detector refuses (wrong depth, size): the cycle skips it
            self.failed += 1
            self.errors.append(f"{frame.camera} frame {frame.frame_id}: {err}")
            return frame
        self.detected += 1
        self._latency.append((done[0] if done else _time.perf_counter()) - t0)
        return replace(frame, blobs=blobs)

    def _done(self, inflight: deque, *, block: bool) -> Iterator[Frame]:
        """The finished detections, in the order they finished; block: wait for at least one."""
        if not inflight:
            return
        if block:
            _cf.wait([e[0] for e in inflight], timeout=self.wait_s, return_when=_cf.FIRST_COMPLETED)
        for e in [e for e in inflight if e[0].done()]:
            inflight.remove(e)
            yield self._result(*e)
        if block and inflight and not any(e[0].done() for e in inflight) and _time.perf_counter() - inflight[0][2] > self.wait_s:
            fut, frame, *_ = inflight.popleft()  # nothing finished within wait_s: give the oldest up
            fut.cancel()
            self.timeouts += 1
            yield frame

    def frames(self) -> Iterator[Frame]:
        inflight: deque = deque()
        for f in self.source.frames():
            if f.image is None or f.blobs is not None:
                self.passed += 1
                # a tick (time has come to f's) never overtakes the detection of an earlier frame
                while any(e[1].timestamp <= f.timestamp for e in inflight):
                    yield from self._done(inflight, block=True)
                yield from self._done(inflight, block=False)
                yield f
                continue
            origin = f.origin_px if isinstance(f, WindowFrame) else (0, 0)
            inflight.append(self._submit(f, origin))
            yield from self._done(inflight, block=len(inflight) >= self.max_in_flight)
        while inflight:
            yield from self._done(inflight, block=True)

    def stats(self) -> dict:
        """The detection's counters and, when the source has them, the source's (``stats()``)."""
        own = {"detected": self.detected, "passed": self.passed, "timeouts": self.timeouts, "failed": self.failed,
               "errors": list(self.errors)}  # the last 10 failures' reasons
        inner = getattr(self.source, "stats", None)
        return {"detection": own, **({"cameras": inner()} if inner is not None else {})}

    def close(self) -> None:
        try:
            self.source.close()
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)

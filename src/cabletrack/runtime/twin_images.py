"""The twin's cameras in image mode: every camera's frame rendered from the true receiver pose.

:class:`TwinImages` is the ``FrameSource`` of the twin's image mode (``[twin] frames = "images"``):
at each trigger (the frame rate, from the world's start to its end) each camera's image is rendered
by ``sim.render.render_view`` through the TRUE camera model (its calibration errors included), at
the receiver's true pose at that moment and the sun at the frame's time, as ``simulate``'s image
mode (``sim.sensor``). The blobs come from the LED detection (``runtime.detection``, worker
processes); :func:`twin_frames` gives the source ready for the cycle.

Readout window (ROI). A full frame of the mosaic's cameras is 2448 x 2048 px and takes about 0.25 s
to render, 8 of them 2 s per trigger: more than the run's real time at any frame rate above 0.5 Hz
on 2 cores. A tracking camera reads out only the window where the receiver is (machine-vision
cameras set ``OffsetX/OffsetY/Width/Height`` per frame or per sequence); so does the twin:
``roi_margin_px > 0`` renders the window around the projections of the LEDs at the true pose,
widened by the margin and snapped to 16 px, as a plant would from its predicted pose (the margin,
64 px by default, is far more than the prediction error of a tracking receiver, a few px). The
frame is then a :class:`~cabletrack.runtime.detection.WindowFrame` (the window and its origin); the
blobs are in full-frame pixels. A window is about 0.3 x 0.5 Mpx at 30 m: 0.05 s to render.
``roi_margin_px = 0`` renders the full frames.
"""

from __future__ import annotations

import datetime as _dt
from typing import Iterator, Literal, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .backends import TICK_CAMERA, Frame
from .detection import WindowFrame

__all__ = ["Twin", "TwinImages", "window_of", "twin_frames"]

SNAP_PX = 16  # readout windows start and end on this grid (cameras step their ROI in increments)


class Twin(BaseModel):
    """``[twin]`` of run.toml: how the twin's cameras deliver frames."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    frames: Literal["blobs", "images"] = Field("blobs", description="blobs: fast mode; images: rendered frames, detected.")
    roi_margin_px: int = Field(64, ge=0, le=4096, description="Readout window around the LEDs; 0: full frames. [px]")
    bit_depth: Literal[8, 12, 16] = Field(8, description="The rendered frames' bit depth (8: Mono8, else Mono16).")


def window_of(camera, points_W: np.ndarray, margin_px: int) -> tuple[int, int, int, int] | None:
    """The readout window (x0, y0, width, height) [px] around the projections of ``points_W`` (n, 3)
    [m] in ``camera`` (a CameraModel with its pose), widened by ``margin_px`` and snapped to
    SNAP_PX, inside the image; None when no point projects into the image."""
    uv, ok = camera.project(points_W)
    uv = np.asarray(uv, float).reshape(-1, 2)[np.asarray(ok, bool).reshape(-1)]
    W, H = camera.width, camera.height
    inside = (uv[:, 0] > -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < H - 0.5)
    if not inside.any():
        return None
    lo = np.floor(uv[inside].min(0) - margin_px)
    hi = np.ceil(uv[inside].max(0) + margin_px)
    x0, y0 = (max(int(v) // SNAP_PX * SNAP_PX, 0) for v in lo)
    x1 = min(-(-int(hi[0]) // SNAP_PX) * SNAP_PX, W)
    y1 = min(-(-int(hi[1]) // SNAP_PX) * SNAP_PX, H)
    return x0, y0, x1 - x0, y1 - y0


def windowed(camera, x0: int, y0: int, w: int, h: int):
    """The camera model of a readout window: the same lens, the principal point moved by the origin."""
    K = np.array(camera.K, float)
    K[0, 2] -= x0
    K[1, 2] -= y0
    return camera.replace(width=int(w), height=int(h), K=K)


class TwinImages:
    """The twin's cameras, image mode (``FrameSource``; module docstring). world: the TwinWorld;
    cameras: names; frame_rate_hz [Hz]; roi_margin_px: the window's margin (0: full frames) [px];
    bit_depth: 8 | 12 | 16; exposure_s: the sensor's exposure [s] (None: the SensorModel's).
    ``silence(camera, start, end)`` as TwinFrames. Counters: ``rendered`` frames, ``render_s`` the
    wall time spent rendering [s], ``pixels`` rendered."""

    def __init__(self, world, cameras: Sequence[str], frame_rate_hz: float, *, roi_margin_px: int = 64,
                 bit_depth: int = 8, exposure_s: float | None = None, from_time: _dt.datetime | None = None):
        import math

        from cabletrack.sim.render import SensorModel

        names = [c.name for c in world.cameras_true]
        unknown = [c for c in cameras if c not in names]
        if unknown:
            raise ValueError(f"twin images: unknown camera(s) {unknown}; the plant has {names}")
        if not frame_rate_hz > 0:
            raise ValueError(f"frame_rate_hz must be > 0, got {frame_rate_hz!r}")
        self.world, self.cameras = world, tuple(cameras)
        self._models = [world.cameras_true[names.index(c)] for c in self.cameras]
        self.period = _dt.timedelta(seconds=1.0 / frame_rate_hz)
        self._k0 = 0 if from_time is None else max(0, math.ceil((from_time - world.start) / self.period - 1e-9))
        self.margin = int(roi_margin_px)
        kw = {} if exposure_s is None else {"exposure_s": float(exposure_s)}
        self.sensor = SensorModel(bit_depth=int(bit_depth), **kw)
        self.exposure_s = float(self.sensor.exposure_s)
        self._silent: list[tuple[str, _dt.datetime, _dt.datetime]] = []
        self._closed = False
        self.rendered, self.render_s, self.pixels = 0, 0.0, 0

    def silence(self, camera: str, start: _dt.datetime, end: _dt.datetime) -> None:
        if camera not in self.cameras:
            raise ValueError(f"no camera {camera!r} among {list(self.cameras)}")
        self._silent.append((camera, start, end))

    def render(self, camera_index: int, T_W_R: np.ndarray, t: _dt.datetime, seed: int, sun=None, *,
               window=None, sensor=None):
        """One camera's frame at the pose T_W_R (4, 4) and time t: (image (h, w), (x0, y0), (H, W)).
        window: (x0, y0, w, h) [px] to render (None: around the LEDs, or the full frame); sensor: a
        SensorModel other than this source's (another bit depth)."""
        import time as _time

        from cabletrack.sim.render import render_view, sun_vector_at

        w0 = _time.perf_counter()
        w = self.world
        cam = self._models[camera_index]
        sun = sun_vector_at(w.plant, t) if sun is None else sun
        win = None if window is None else tuple(int(v) for v in window)
        if win is None and self.margin > 0:
            P = w.plant.led_positions_m @ T_W_R[:3, :3].T + T_W_R[:3, 3]
            win = window_of(cam, P, self.margin)
        x0, y0 = (0, 0) if win is None else win[:2]
        view = cam if win is None else windowed(cam, *win)
        img = render_view(w.plant, view, T_W_R, sun, sensor=sensor or self.sensor, seed=seed).image
        self.rendered += 1
        self.pixels += img.size
        self.render_s += _time.perf_counter() - w0
        return img, (x0, y0), (cam.height, cam.width)

    def frames(self) -> Iterator[WindowFrame]:
        from cabletrack.sim.render import sun_vector_at

        w, k = self.world, self._k0
        while not self._closed:
            t = w.start + k * self.period
            if t > w.end:
                return
            yield Frame(TICK_CAMERA, k, t)  # rendered only once the cycle has come to t (backends.TICK_CAMERA)
            T = w.pose_at(t)  # the pose of this trigger (the drums move between commands): every camera sees it
            sun = sun_vector_at(w.plant, t)
            for i, name in enumerate(self.cameras):
                if any(c == name and a <= t < b for c, a, b in self._silent):
                    continue
                img, origin, full = self.render(i, T, t, int(w.rng_sensor.integers(2**31)), sun)
                yield WindowFrame(name, k, t, self.exposure_s, image=img, origin_px=origin, full_shape=full)
            k += 1

    def close(self) -> None:
        self._closed = True


def twin_frames(cfg, world, *, from_time=None):
    """The twin's frame source for a resolved RunConfig: fast mode's TwinFrames, or (``[twin] frames
    = "images"``) TwinImages behind the LED detection's worker pool (``[detection]``); from_time: a
    restart's first frame time (the frames before it are not sent again)."""
    from .detection import DetectingSource, Detection
    from .twin import TwinFrames

    twin = getattr(cfg, "twin", None) or Twin()
    if twin.frames == "blobs":
        return TwinFrames(world, cfg.cameras, cfg.rates.frame_rate_hz, from_time=from_time)
    src = TwinImages(world, cfg.cameras, cfg.rates.frame_rate_hz, roi_margin_px=twin.roi_margin_px,
                     bit_depth=twin.bit_depth, from_time=from_time)
    return DetectingSource.from_config(src, getattr(cfg, "detection", None) or Detection())

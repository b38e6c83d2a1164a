"""The cameras' thumbnails: a frame source that puts each camera's latest frame on the status board.

:class:`ViewTap` wraps the service's :class:`~cabletrack.runtime.backends.FrameSource` and passes
every frame through unchanged; a few times a second of wall time it puts a
:class:`~cabletrack.runtime.status.FrameView` per camera on the board: the frame's image reduced to a
thumbnail (none in fast mode: the page draws the blobs on a blank sensor), the detected blobs, and
the LEDs predicted where the camera should see them at the latest measured pose (the target's when
there is none), through the plant's calibrated cameras with the body's occlusion
(``pose.visibility.visible_leds``).
"""

from __future__ import annotations

import base64
import time as _time

import numpy as np

from cabletrack.runtime.status import FrameView, StatusBoard

__all__ = ["ViewTap", "view_dict", "THUMB_WIDTH_PX"]

THUMB_WIDTH_PX = 240  # thumbnail width [px]
VIEW_PERIOD_S = 0.25  # wall time between two rounds of views [s]: the page shows them at 2 Hz or more


class ViewTap:
    """A FrameSource that passes ``source``'s frames through and puts frame views on ``board``.

    plant: the Plant (its cameras and LEDs); period_s: wall time between rounds of views [s]."""

    def __init__(self, source, board: StatusBoard, plant, *, period_s: float = VIEW_PERIOD_S):
        from cabletrack.camera import cameras_from_plant
        from cabletrack.pose import LedLayout

        self.source, self.board, self.period_s = source, board, float(period_s)
        self.cameras = tuple(source.cameras)
        self._models = {c.name: c for c in cameras_from_plant(plant) if c.name in self.cameras}
        self._layout = LedLayout.from_plant(plant)
        self._latest: dict = {}
        self._next = 0.0

    def __getattr__(self, name):
        """What the cycle asks of its frame source beyond frames() (detection latency, traffic
        counts) is the wrapped source's: the tap only looks."""
        if name.startswith("__") or name in ("source", "board", "period_s"):
            raise AttributeError(name)
        return getattr(self.source, name)

    def frames(self):
        for f in self.source.frames():
            if f.image is None and f.blobs is None:
                yield f  # a tick (runtime.backends.TICK_CAMERA): nothing to show
                continue
            self._latest[f.camera] = f
            now = _time.perf_counter()
            if now >= self._next:
                self._next = now + self.period_s
                self._put_views()
            yield f

    def close(self) -> None:
        self.source.close()

    def _predicted(self) -> dict:
        from cabletrack.pose.visibility import visible_leds

        snap = self.board.latest()
        if snap is None:
            return {}
        T = snap.measured_T_W_R if snap.measured_valid and snap.measured_T_W_R is not None else snap.target_T_W_R
        if T is None:
            return {}
        names = [n for n in self.cameras if n in self._models]
        uv, vis = visible_leds([self._models[n] for n in names], self._layout, np.asarray(T, float))
        return {n: uv[k, vis[k]] for k, n in enumerate(names)}

    def _put_views(self) -> None:
        predicted = self._predicted()
        for name, f in self._latest.items():
            cam = self._models.get(name)
            if cam is None:
                continue
            scale = THUMB_WIDTH_PX / cam.width
            if f.image is not None:
                img = np.asarray(f.image)
                img = img if img.ndim == 2 else img.mean(axis=-1)
                step = max(1, int(round(1 / scale)))
                img = img[::step, ::step]
                if img.dtype != np.uint8:  # 16-bit sensors: the top 8 bits of their range
                    top = float(np.max(img)) if img.size else 1.0
                    img = np.clip(img * (255.0 / max(top, 1.0)), 0, 255).astype(np.uint8)
                scale = 1.0 / step
            else:
                img = np.zeros((0, 0), np.uint8)
            uv = np.zeros((0, 2)) if f.blobs is None else np.asarray(f.blobs.uv, float).reshape(-1, 2)
            self.board.put_view(FrameView(name, img, scale, uv, predicted.get(name, np.zeros((0, 2))), f.timestamp))


def _png_base64(img: np.ndarray) -> str | None:
    if img.size == 0:
        return None
    import cv2

    ok, buf = cv2.imencode(".png", img)
    return base64.b64encode(buf.tobytes()).decode("ascii") if ok else None


def view_dict(view: FrameView) -> dict:
    """A frame view as JSON data: camera, time, scale [1], detected / predicted (n, 2) [px, sensor
    pixels, rounded to 0.1 px], image: a base64 PNG thumbnail or None (fast mode: no image)."""
    r = lambda a: np.round(np.asarray(a, float).reshape(-1, 2), 1).tolist()  # noqa: E731
    return {"camera": view.camera, "time": None if view.time is None else view.time.isoformat(),
            "scale": float(view.scale), "detected": r(view.detected_uv), "predicted": r(view.predicted_uv),
            "image": _png_base64(np.asarray(view.image))}

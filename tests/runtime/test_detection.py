"""LED detection in worker processes: the pool's blobs are the in-process detector's, bit for bit;
a window's blobs are in full-frame pixels; frames that carry blobs pass through; a frame the
detector refuses is delivered blob-less and counted; the per-frame latency is reported."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from cabletrack.control.safety import stow_pose
from cabletrack.runtime.backends import Blobs, Frame
from cabletrack.runtime.detection import DetectingSource, WindowFrame
from cabletrack.sim.render import render_view
from cabletrack.vision import detect_leds

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


class ListSource:
    def __init__(self, frames):
        self._frames, self.cameras, self.closed = frames, tuple(dict.fromkeys(f.camera for f in frames)), False

    def frames(self):
        yield from self._frames

    def close(self):
        self.closed = True


@pytest.fixture(scope="module")
def images(mosaic, cams):
    T = stow_pose(mosaic)
    return [render_view(mosaic, c, T, None, seed=k).image for k, c in enumerate(cams[:4])]


@pytest.mark.timeout(120)
def test_pool_equals_in_process_detector(images, cams):
    frames = [Frame(c.name, 0, T0, image=img) for c, img in zip(cams, images)]
    x0, y0 = 400, 300  # a window of the first image, read out as a camera's ROI would be
    win = images[0][y0:y0 + 1200, x0:x0 + 1600]
    frames.append(WindowFrame("roi", 0, T0, image=win, origin_px=(x0, y0)))
    frames.append(Frame("fast", 0, T0, blobs=Blobs(np.zeros((1, 2)), np.ones(1))))
    frames.append(Frame("bad", 0, T0, image=np.zeros((4, 4, 7), np.float64)))  # not a grey frame
    src = ListSource(frames)
    det = DetectingSource(src, workers=2, sigma_floor_px=0.0)
    try:
        out = {f.camera: f for f in det.frames()}
        lat = det.take_latency()
    finally:
        det.close()
    assert src.closed and set(out) == {f.camera for f in frames}
    for c, img in zip(cams, images):  # independent: the detector called here, in this process
        d = detect_leds(img)
        assert len(d) >= 4
        np.testing.assert_array_equal(out[c.name].blobs.uv, d.xy)
        np.testing.assert_array_equal(out[c.name].blobs.sigma_px, d.sigma_px)
    # the window's blobs are the full frame's LEDs inside it, in full-frame pixels
    full = out[cams[0].name].blobs.uv
    inside = full[(full[:, 0] > x0 + 8) & (full[:, 0] < x0 + 1592) & (full[:, 1] > y0 + 8) & (full[:, 1] < y0 + 1192)]
    d = np.linalg.norm(out["roi"].blobs.uv[:, None] - inside[None], axis=2)
    assert len(inside) >= 3 and d.min(axis=0).max() < 0.05
    assert out["fast"].blobs.uv.shape == (1, 2) and out["bad"].blobs is None
    assert (det.detected, det.passed, det.failed) == (5, 1, 1) and "bad frame 0" in det.errors[0]
    assert 0 < lat["detection_p50"] <= lat["detection"] < 60


@pytest.mark.timeout(60)
def test_sigma_floor(images, cams):
    det = DetectingSource(ListSource([Frame(cams[0].name, 0, T0, image=images[0])]), workers=1, sigma_floor_px=0.5)
    try:
        (f,) = list(det.frames())
    finally:
        det.close()
    assert np.all(f.blobs.sigma_px == 0.5)  # the detector's own sigma is ~0.02 px

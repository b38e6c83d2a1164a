"""The twin's image mode: a readout window renders what the full frame shows there (the same LEDs,
at the same full-frame pixels); the rendered frames' detected blobs are the true projections; and a
short noon run in image mode tracks as fast mode does on the same window and seed (true position
error p95 within 10 %)."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from cabletrack.runtime.backends import TICK_CAMERA, SourceClock
from cabletrack.runtime.config import default_config, resolve
from cabletrack.runtime.cycle import Backends, Cycle
from cabletrack.runtime.detection import DetectingSource, WindowFrame
from cabletrack.runtime.summary import summarize
from cabletrack.runtime.telemetry import TelemetryWriter, read_cycles
from cabletrack.runtime.twin import TwinWorld, twin_backends
from cabletrack.runtime.twin_images import TwinImages, window_of, windowed
from cabletrack.sim.render import render_view, sun_vector_at
from cabletrack.vision import detect_leds

START = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
CAMERAS = ["e-low", "n-high", "w-low", "s-high"]


def test_window_renders_the_full_frame_there(mosaic):
    w = TwinWorld(mosaic, START, START + dt.timedelta(seconds=10), 5.0)
    cam = w.cameras_true[0]
    P = mosaic.led_positions_m @ w.T_W_R[:3, :3].T + w.T_W_R[:3, 3]
    x0, y0, ww, hh = window_of(cam, P, 64)
    assert x0 % 16 == 0 and y0 % 16 == 0 and ww * hh < 0.2 * cam.width * cam.height
    win = windowed(cam, x0, y0, ww, hh)
    uv_full, ok = cam.project(P)
    uv_win, ok_w = win.project(P)
    np.testing.assert_allclose(uv_win[ok] + [x0, y0], uv_full[ok], atol=1e-9)  # the same lens
    sun = sun_vector_at(mosaic, START)
    full = detect_leds(render_view(mosaic, cam, w.T_W_R, sun, noise=False).image).xy
    part = detect_leds(render_view(mosaic, win, w.T_W_R, sun, noise=False).image).xy + [x0, y0]
    d = np.linalg.norm(part[:, None] - full[None], axis=2)
    assert len(part) == len(full) >= 8 and d.min(axis=1).max() < 0.02


@pytest.mark.timeout(120)
def test_rendered_frames_detect_the_true_projections(mosaic):
    w = TwinWorld(mosaic, START, START + dt.timedelta(seconds=1), 5.0)
    src = DetectingSource(TwinImages(w, CAMERAS[:2], 1.0), workers=1)
    try:
        frames = [f for f in src.frames() if f.camera != TICK_CAMERA]
    finally:
        src.close()
    assert sorted((f.camera, f.frame_id) for f in frames) == [(c, k) for c in sorted(CAMERAS[:2]) for k in (0, 1)]
    names = [c.name for c in w.cameras_true]
    P = mosaic.led_positions_m @ w.T_W_R[:3, :3].T + w.T_W_R[:3, 3]
    for f in frames:
        assert isinstance(f, WindowFrame) and f.full_shape == (2048, 2448) and f.image.dtype == np.uint8
        cam = w.cameras_true[names.index(f.camera)]
        uv = np.asarray(cam.project(P)[0])  # independent: the true camera's projection
        d = np.linalg.norm(f.blobs.uv[:, None] - uv[None], axis=2).min(axis=1)
        assert len(d) >= 8 and np.median(d) < 0.2


def run(path, frames_mode: str, minutes: float = 2.0):
    cfg = default_config("mosaic-30m", "twin", start_utc=START, end_utc=START + dt.timedelta(minutes=minutes),
                         speed="max")
    cfg = cfg.model_copy(update={"cameras": CAMERAS, "rates": cfg.rates.model_copy(update={"frame_rate_hz": 0.2}),
                                 "twin": cfg.twin.model_copy(update={"frames": frames_mode})})
    cfg, plant = resolve(cfg)
    clock = SourceClock(START - dt.timedelta(minutes=5))
    frames, drives, weather, world = twin_backends(cfg, plant, clock, seed=0)
    writer = TelemetryWriter(path, cables=drives.cables)
    try:
        out = Cycle(cfg, plant, Backends(frames, drives, weather, clock, world.truth), writer).run()
    finally:
        frames.close()
        writer.close()
    return out, summarize(path)["true"], read_cycles(path)


@pytest.mark.timeout(180)
def test_image_mode_tracks_as_fast_mode(tmp_path):
    out_i, img, df = run(tmp_path / "images.sqlite", "images")
    out_f, fast, _ = run(tmp_path / "fast.sqlite", "blobs")
    assert out_i.cycles == out_f.cycles == 25 and out_i.state == "TRACKING"
    # the winches are servos: the slew from the stow ends within a cycle of each other in the two modes
    assert abs(img["tracking_cycles"] - fast["tracking_cycles"]) <= 1 and min(img["tracking_cycles"], fast["tracking_cycles"]) >= 18
    assert abs(img["position_error_p95_m"] / fast["position_error_p95_m"] - 1) < 0.10
    assert img["position_error_p95_m"] < 0.040
    lat = df["latency_s"].iloc[-1]
    assert 0 < lat["detection_p50"] <= lat["detection"] < lat["frames"] + lat["pose"] + 60

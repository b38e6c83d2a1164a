"""The replay frame sources against files written by cabletrack's own writers (observations JSON
Lines, images with cv2.imwrite), the replay weather, and the clocks (real, scaled, as fast as sources)."""

from __future__ import annotations

import datetime as dt
import math
import time

import cv2
import numpy as np
import pytest

from cabletrack.exchange.observations import Observations, write_observations
from cabletrack.runtime.backends import (Clock, FrameSource, RealTimeClock, ReplayImages, ReplayObservations,
                                         ReplayWeather, ScaledClock, SourceClock, Weather, make_clock, parse_utc,
                                         replay_frames)

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def observation_frames(rng, n=4):
    frames = []
    for k in range(n):
        uv = {"ne-1": rng.uniform(0, 2000, (5, 2)), "sw-2": rng.uniform(0, 2000, (3, 2))}
        sig = {"ne-1": rng.uniform(0.1, 0.5, 5), "sw-2": np.full(3, np.nan)}
        if k == 2:  # sw-2 sent no frame for trigger 2; ne-1's frame has no blobs at trigger 3
            del uv["sw-2"], sig["sw-2"]
        if k == 3:
            uv["ne-1"], sig["ne-1"] = np.empty((0, 2)), np.empty(0)
        ids = {"ne-1": np.array(["led1", "", "led3", "led4", "led5"][: len(uv["ne-1"])])}
        frames.append(Observations(uv=uv, sigma_px=sig, ids=ids,
                                   time=(T0 + dt.timedelta(seconds=0.1 * k)).isoformat()))
    return frames


def test_replay_observations_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    obs = observation_frames(rng)
    path = tmp_path / "obs.jsonl"
    write_observations(path, obs)
    src = ReplayObservations(path, exposure_s=2e-4)
    assert isinstance(src, FrameSource)
    assert src.cameras == ("ne-1", "sw-2") and src.start == T0
    frames = list(src.frames())
    assert [(f.camera, f.frame_id) for f in frames] == [("ne-1", 0), ("sw-2", 0), ("ne-1", 1), ("sw-2", 1),
                                                         ("ne-1", 2), ("ne-1", 3), ("sw-2", 3)]
    for f in frames:
        o = obs[f.frame_id]
        assert f.timestamp == T0 + dt.timedelta(seconds=0.1 * f.frame_id) and f.timestamp.tzinfo is not None
        assert f.exposure_s == 2e-4 and f.image is None
        np.testing.assert_array_equal(f.blobs.uv, o.uv[f.camera].reshape(-1, 2))  # exact: shortest repr
        np.testing.assert_array_equal(f.blobs.sigma_px, o.sigma_px[f.camera])
        if f.camera == "ne-1" and len(f.blobs.uv):
            assert list(f.blobs.ids) == list(o.ids["ne-1"])
        elif f.camera == "sw-2":
            assert f.blobs.ids is None
    assert len(frames[5].blobs.uv) == 0  # an empty frame is still a frame
    only = ReplayObservations(path, cameras=["sw-2"])
    assert {f.camera for f in only.frames()} == {"sw-2"}
    assert replay_frames(path).cameras == src.cameras


def test_replay_observations_errors(tmp_path):
    path = tmp_path / "obs.jsonl"
    write_observations(path, [Observations(uv={"a": np.zeros((1, 2))}, time=T0.isoformat()),
                              Observations(uv={"a": np.zeros((1, 2))}, time=None)])
    with pytest.raises(ValueError, match="frame 1 has no time"):
        ReplayObservations(path)
    write_observations(path, [Observations(uv={"a": np.zeros((1, 2))}, time="2026-06-21T12:00:00")] * 2)
    with pytest.raises(ValueError, match="no UTC offset"):
        ReplayObservations(path)
    write_observations(path, [Observations(uv={"a": np.zeros((1, 2))}, time=T0.isoformat())] * 2)
    with pytest.raises(ValueError, match=r"no frames of camera\(s\) \['b'\]; it has \['a'\]"):
        ReplayObservations(path, cameras=["a", "b"])
    with pytest.raises(ValueError, match="no recording"):
        replay_frames(tmp_path / "absent.jsonl")


def write_image_recording(folder, rows):
    folder.mkdir()
    lines = ["camera,frame_id,time_utc,exposure_s,file"]
    for cam, fid, t, exp, img in rows:
        name = f"{cam}_{fid:04d}.png"
        assert cv2.imwrite(str(folder / name), img)
        lines.append(f"{cam},{fid},{t},{exp},{name}")
    (folder / "timestamps.csv").write_text("\n".join(lines) + "\n")


def test_replay_images(tmp_path):
    rng = np.random.default_rng(2)
    imgs = {(c, k): rng.integers(0, 4096, (6, 8), dtype=np.uint16) for c in ("a", "b") for k in range(3)}
    # written out of order, with a Z time and an offset time: delivered in time order
    rows = [("b", 2, "2026-06-21T12:00:00.2Z", "", imgs["b", 2]),
            ("a", 0, "2026-06-21T14:00:00+02:00", 1e-4, imgs["a", 0]),
            ("b", 0, "2026-06-21T12:00:00+00:00", 1e-4, imgs["b", 0]),
            ("a", 1, "2026-06-21T12:00:00.1+00:00", 1e-4, imgs["a", 1]),
            ("b", 1, "2026-06-21T12:00:00.1Z", 1e-4, imgs["b", 1]),
            ("a", 2, "2026-06-21T12:00:00.2Z", 1e-4, imgs["a", 2])]
    write_image_recording(tmp_path / "rec", rows)
    src = replay_frames(tmp_path / "rec", cameras=["a", "b"])
    assert isinstance(src, ReplayImages) and src.start == T0
    frames = list(src.frames())
    assert [(f.camera, f.frame_id) for f in frames] == [("a", 0), ("b", 0), ("a", 1), ("b", 1), ("a", 2), ("b", 2)]
    for f in frames:
        assert f.timestamp == T0 + dt.timedelta(seconds=0.1 * f.frame_id)
        np.testing.assert_array_equal(f.image, imgs[f.camera, f.frame_id])  # 16-bit survives
        assert f.image.dtype == np.uint16 and f.blobs is None
    assert math.isnan(frames[-1].exposure_s) and frames[0].exposure_s == 1e-4


def test_replay_images_errors(tmp_path):
    img = np.zeros((4, 4), np.uint8)
    write_image_recording(tmp_path / "rec", [("a", 0, "2026-06-21T12:00:00", "", img)])
    with pytest.raises(ValueError, match="line 2: time .* has no UTC offset"):
        ReplayImages(tmp_path / "rec")
    (tmp_path / "rec" / "timestamps.csv").write_text("camera,frame_id,time_utc,file\na,0,2026-06-21T12:00:00Z,x.png\n")
    with pytest.raises(ValueError, match="line 2: image 'x.png' not found"):
        ReplayImages(tmp_path / "rec")
    (tmp_path / "rec" / "timestamps.csv").write_text("camera,time_utc,file\n")
    with pytest.raises(ValueError, match=r"missing column\(s\) \['frame_id'\]"):
        ReplayImages(tmp_path / "rec")
    with pytest.raises(ValueError, match="no timestamps file"):
        ReplayImages(tmp_path)


def test_replay_weather(tmp_path):
    p = tmp_path / "wind.csv"
    p.write_text("time_utc,speed_m_s,direction_deg\n2026-06-21T12:00:10Z,12.5,270\n2026-06-21T12:00:00Z,3,\n")
    w = ReplayWeather(p)
    assert isinstance(w, Weather)
    assert w.wind(T0 - dt.timedelta(seconds=1)) is None
    r = w.wind(T0 + dt.timedelta(seconds=5))
    assert r.speed_m_s == 3 and math.isnan(r.direction_rad) and r.time == T0
    r = w.wind(T0 + dt.timedelta(seconds=10))
    assert r.speed_m_s == 12.5 and r.direction_rad == pytest.approx(1.5 * math.pi)
    p.write_text("time_utc,speed_m_s\n2026-06-21T12:00:00Z,-1\n")
    with pytest.raises(ValueError, match="line 2: speed_m_s must be >= 0"):
        ReplayWeather(p)


def test_source_clock_runs_as_fast_as_the_sources():
    c = SourceClock(T0)
    assert isinstance(c, Clock) and c.now() == T0
    wall = time.monotonic()
    c.sleep_until(T0 + dt.timedelta(hours=1))  # an hour of source time at once
    assert time.monotonic() - wall < 0.1 and c.now() == T0 + dt.timedelta(hours=1)
    c.advance_to(T0)  # never backwards
    assert c.now() == T0 + dt.timedelta(hours=1)
    c.advance_by(0.5)
    assert c.now() == T0 + dt.timedelta(hours=1, seconds=0.5)
    with pytest.raises(ValueError, match="forward"):
        c.advance_by(-1)
    with pytest.raises(ValueError, match="timezone-aware"):
        c.advance_to(dt.datetime(2026, 6, 21))


def test_scaled_clock_runs_speed_times_the_wall():
    speed = 40.0
    c = ScaledClock(T0, speed)
    wall = time.monotonic()
    c.sleep_until(T0 + dt.timedelta(seconds=2.0))  # 2 s of source time: 50 ms of wall time
    elapsed = time.monotonic() - wall
    assert c.now() >= T0 + dt.timedelta(seconds=2.0)
    assert 2.0 / speed * 0.99 <= elapsed < 2.0 / speed + 0.5  # never early; late only by scheduling
    with pytest.raises(ValueError, match="speed"):
        ScaledClock(T0, 0)
    time.sleep(0.05)  # 2 s of source time more: restart reads the start again
    c.restart()
    assert T0 <= c.now() < T0 + dt.timedelta(seconds=0.5)


def test_real_time_clock_and_make_clock():
    c = RealTimeClock()
    now = dt.datetime.now(dt.timezone.utc)
    assert abs((c.now() - now).total_seconds()) < 1 and c.now().tzinfo is not None
    wall = time.monotonic()
    c.sleep_until(now - dt.timedelta(seconds=10))  # the past: at once
    c.sleep_until(c.now() + dt.timedelta(seconds=0.02))
    assert 0.015 < time.monotonic() - wall < 0.5
    assert isinstance(make_clock("max", T0), SourceClock)
    assert isinstance(make_clock(1), RealTimeClock)
    assert isinstance(make_clock(60, T0), ScaledClock) and make_clock(60, T0).speed == 60
    with pytest.raises(ValueError, match="needs a start time"):
        make_clock(60)
    with pytest.raises(ValueError, match="needs the start time"):
        make_clock("max")
    assert parse_utc("2026-06-21T14:00:00+02:00", "x") == T0

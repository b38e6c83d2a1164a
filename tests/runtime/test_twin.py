"""The twin backends: they satisfy the runtime's interfaces; frames are the true cameras' projections
of the LEDs at the frame rate (a silenced camera sends none); the drives put a twin without errors
where the nominal model says (IK -> FK round trip) and guard the winches' speed; the weather is the
twin's wind, as speed and direction."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from cabletrack.control.nominal import nominal_model
from cabletrack.control.safety import stow_pose
from cabletrack.plant import load_plant
from cabletrack.runtime.backends import Drives, FrameSource, SourceClock, Weather
from cabletrack.runtime.twin import TwinDrives, TwinFrames, TwinWeather, TwinWorld
from cabletrack.sim.twin import TwinErrors, WindSpec

START = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


@pytest.fixture(scope="module")
def plant():
    return load_plant("mosaic-30m")


def world(plant, **kw):
    return TwinWorld(plant, START, START + dt.timedelta(seconds=20), 5.0, **kw)


def test_interfaces(plant):
    w = world(plant)
    clock = SourceClock(START)
    assert isinstance(TwinFrames(w, ["e-low"], 1.0), FrameSource)
    assert isinstance(TwinDrives(w, clock), Drives)
    assert isinstance(TwinWeather(w), Weather)


def test_frames_are_the_true_projections(plant):
    w = world(plant, noise_px=0.0, spurious=0.0)
    src = TwinFrames(w, ["e-low", "n-high"], 2.0)
    src.silence("n-high", START + dt.timedelta(seconds=5), START + dt.timedelta(seconds=10))
    frames = list(src.frames())
    ids = {c: [f.frame_id for f in frames if f.camera == c] for c in src.cameras}
    assert ids["e-low"] == list(range(41))  # 20 s at 2 Hz, both ends
    assert ids["n-high"] == [k for k in range(41) if not 10 <= k < 20]
    f = frames[0]
    assert f.timestamp == START and (frames[2].timestamp - START).total_seconds() == 0.5
    cam = w.cameras_true[[c.name for c in w.cameras_true].index("e-low")]
    # independent: the true camera's projection of the LEDs at the true pose
    P_W = (w.T_W_R[:3, :3] @ plant.led_positions_m.T).T + w.T_W_R[:3, 3]
    uv_all = np.asarray(cam.project(P_W)[0]).reshape(-1, 2)
    d = np.linalg.norm(f.blobs.uv[:, None, :] - uv_all[None], axis=2).min(axis=1)
    assert len(f.blobs.uv) >= 4 and d.max() < 1e-6
    assert np.isnan(f.blobs.sigma_px).all()


def test_drives_round_trip_and_speed_guard(plant):
    w = world(plant, errors=TwinErrors.none(), wind=WindSpec(mean_m_s=0.0))
    clock = SourceClock(START)
    drives = TwinDrives(w, clock)
    assert drives.feedback() is None
    T = stow_pose(plant)
    T[:3, 3] += [0.05, -0.03, 0.02]
    L = nominal_model(plant).ik(T, np.zeros(3)).unstretched_lengths
    drives.command(START, L)
    fb = drives.feedback()
    np.testing.assert_allclose(w.T_W_R[:3, 3], T[:3, 3], atol=2e-3)
    np.testing.assert_allclose(fb.drum_angles_rad, L / plant.winch.drum_radius_m)
    assert fb.tensions_n.shape == (len(plant.cables),) and fb.fault == ""
    # a step of 1 m in 1 s is cut to the winch's speed
    drives.command(START + dt.timedelta(seconds=1), L + 1.0)
    got = drives.feedback().drum_angles_rad * plant.winch.drum_radius_m
    np.testing.assert_allclose(got - L, plant.winch.max_speed_m_s * 1.0)


def test_weather_is_the_twins_wind(plant):
    w = world(plant, wind=WindSpec(mean_m_s=8.0))
    r = TwinWeather(w).wind(START + dt.timedelta(seconds=7))
    v = w.wind_W[1]  # the sample at 5 s is in force at 7 s
    assert r.speed_m_s == pytest.approx(np.hypot(v[0], v[1]))
    back = -r.speed_m_s * np.array([np.sin(r.direction_rad), np.cos(r.direction_rad)])  # blows away from it
    np.testing.assert_allclose(back, v[:2], atol=1e-12)

"""The twin backends: they satisfy the runtime's interfaces; frames are the true cameras' projections
of the LEDs at the frame rate (a silenced camera sends none); the drives put a twin without errors
where the nominal model says (IK -> FK round trip) and move as servos (a first-order lag for a small
step, the speed and acceleration limits for a large one); the faults (a deaf drive, corrupt blobs, a
gust) and the plant state that survives a crash; the weather is the twin's wind."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from cabletrack.cdpr.drum import drum_from_plant
from cabletrack.control.nominal import nominal_model
from cabletrack.control.safety import stow_pose
from cabletrack.plant import load_plant
from cabletrack.runtime.backends import TICK_CAMERA, Drives, FrameSource, SourceClock, Weather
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
    frames = [f for f in src.frames() if f.camera != TICK_CAMERA]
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


def test_a_triggers_frames_see_the_commands_made_before_it(plant):
    """The cycle looks one frame ahead (is it past this period?): the twin answers with a tick, and
    makes the trigger's frames only when asked again, after the period's command moved the plant.
    (Without the tick, at one trigger per period every frame showed the pose of a period before.)"""
    w = world(plant, noise_px=0.0, spurious=0.0, errors=TwinErrors.none(), wind=WindSpec(mean_m_s=0.0))
    clock = SourceClock(START)
    drives = TwinDrives(w, clock)
    model = nominal_model(plant)
    T0 = stow_pose(plant)
    drives.command(START, model.ik(T0, np.zeros(3)).unstretched_lengths)
    src = TwinFrames(w, ["e-low"], 0.2)
    it = src.frames()
    assert next(it).camera == TICK_CAMERA  # the trigger at START
    assert next(it).camera == "e-low"
    ahead = next(it)  # the cycle's look-ahead, made before the command below
    assert ahead.camera == TICK_CAMERA and ahead.timestamp == START + dt.timedelta(seconds=5) and ahead.blobs is None
    T1 = T0.copy()
    T1[:3, 3] += [0.20, 0.0, 0.0]
    drives.command(START + dt.timedelta(seconds=0.01), model.ik(T1, np.zeros(3)).unstretched_lengths)
    f = next(it)  # the trigger at START + 5 s: the receiver has moved 0.2 m since
    assert f.camera == "e-low" and f.timestamp == START + dt.timedelta(seconds=5)
    cam = w.cameras_true[[c.name for c in w.cameras_true].index("e-low")]

    def off(T):  # independent: the true camera's projection of the LEDs at a pose
        uv = np.asarray(cam.project((T[:3, :3] @ plant.led_positions_m.T).T + T[:3, 3])[0]).reshape(-1, 2)
        return np.linalg.norm(f.blobs.uv[:, None, :] - uv[None], axis=2).min(axis=1).max()

    T_now = w.pose_at(f.timestamp)
    assert np.linalg.norm(T_now[:3, 3] - T1[:3, 3]) < 5e-3  # the servo has arrived (5 s, 0.2 s lag)
    assert off(T_now) < 1e-6 and off(T0) > 1.0  # 0.2 m is 3.5 px in e-low


def test_drives_round_trip(plant):
    w = world(plant, errors=TwinErrors.none(), wind=WindSpec(mean_m_s=0.0))
    clock = SourceClock(START)
    drives = TwinDrives(w, clock)
    assert drives.feedback() is None
    T = stow_pose(plant)
    T[:3, 3] += [0.05, -0.03, 0.02]
    L = nominal_model(plant).ik(T, np.zeros(3)).unstretched_lengths
    drives.command(START, L)  # the first set-point: where the parked drums are
    fb = drives.feedback()
    np.testing.assert_allclose(w.T_W_R[:3, 3], T[:3, 3], atol=2e-3)
    np.testing.assert_allclose(fb.drum_angles_rad, drum_from_plant(plant).angle_from_length(L))
    assert fb.tensions_n.shape == (len(plant.cables),) and fb.fault == ""


def _step_response(plant, step_m, seconds, dt=0.05, response_s=0.2):
    w = world(plant, errors=TwinErrors.none(), wind=WindSpec(mean_m_s=0.0))
    clock = SourceClock(START)
    drives = TwinDrives(w, clock, response_s=response_s)
    L = nominal_model(plant).ik(stow_pose(plant), np.zeros(3)).unstretched_lengths
    drives.command(START, L)
    drives.command(START, L + step_m)
    t, x = [0.0], [np.zeros(len(L))]
    for k in range(1, int(round(seconds / dt)) + 1):
        clock.advance_to(START + dt_.timedelta(seconds=k * dt))
        t.append(k * dt)
        x.append(drum_from_plant(plant).length_from_angle(drives.feedback().drum_angles_rad) - L)
    return np.array(t), np.array(x), drives, w


dt_ = dt


def test_servo_small_step_is_a_first_order_lag(plant):
    # an acceleration limit far above the step's needs: what is left is the first-order lag
    fast = plant.model_copy(update={"winch": plant.winch.model_copy(update={"max_accel_m_s2": 1e3})})
    t, x, _, _ = _step_response(fast, 1e-3, 1.0, response_s=0.2)
    expected = 1e-3 * (1 - np.exp(-t / 0.2))  # analytic, continuous time
    np.testing.assert_allclose(x, expected[:, None] * np.ones(x.shape[1]), atol=0.03e-3)  # Euler, 10 ms steps


def test_servo_large_step_within_speed_and_acceleration(plant):
    v, a = plant.winch.max_speed_m_s, plant.winch.max_accel_m_s2
    t, x, drives, w = _step_response(plant, 0.5, 12.0, dt=0.05)
    speed = np.diff(x[:, 0]) / np.diff(t)
    assert speed.max() <= v * (1 + 1e-9)
    assert np.abs(np.diff(speed) / 0.05).max() <= a * (1 + 1e-6)
    # trapezoid: accelerate v/a = 2 s, cruise, brake 2 s: 0.5 m takes 0.5 / v + v / a = 7 s
    reach = t[np.argmax(np.abs(x[:, 0] - 0.5) < 1e-4)]
    assert 0.5 / v + v / a - 0.2 <= reach <= 0.5 / v + v / a + 0.5  # (0.1 mm short of it: 0.06 s early)
    assert np.abs(x[-1] - 0.5).max() < 1e-6  # at rest on the set-point
    assert drives.settles <= 20  # re-settled while moving at most once a second, and once at rest


def test_drive_faults_and_restore(plant, tmp_path):
    w = world(plant)
    clock = SourceClock(START)
    state = tmp_path / "twin.json"
    drives = TwinDrives(w, clock, state_path=state)
    L = nominal_model(plant).ik(stow_pose(plant), np.zeros(3)).unstretched_lengths
    drives.command(START, L)
    drives.stop_answering(START + dt.timedelta(seconds=1), START + dt.timedelta(seconds=3))
    clock.advance_by(2.0)
    before = drives.feedback()
    drives.command(clock.now(), L + 0.1)  # not taken
    clock.advance_by(0.5)
    assert drives.feedback() is before and before.time == START + dt.timedelta(seconds=1)  # stale
    clock.advance_by(1.0)
    fb = drives.feedback()
    assert fb.time == clock.now()
    np.testing.assert_allclose(drum_from_plant(plant).length_from_angle(fb.drum_angles_rad), L, atol=1e-9)
    drives.command(clock.now(), L + 0.01)
    # a crash of the service: a new twin over the same world's seed continues from the saved state
    w2 = world(plant)
    d2 = TwinDrives(w2, clock, state_path=state)
    assert d2.restore() == clock.now()
    np.testing.assert_allclose(w2.T_W_R, w.T_W_R)
    clock.advance_by(5.0)
    drives.advance(clock.now())
    np.testing.assert_allclose(d2.feedback().drum_angles_rad, drives.feedback().drum_angles_rad, atol=1e-12)
    state.write_text("{}")
    with pytest.raises(ValueError, match="cannot restore the twin's plant state"):
        d2.restore()


def test_corrupt_blobs_and_gust(plant):
    w = world(plant, noise_px=0.0, spurious=0.0)
    src = TwinFrames(w, ["e-low"], 1.0)
    src.corrupt("e-low", START + dt.timedelta(seconds=2), START + dt.timedelta(seconds=4))
    frames = [f for f in src.frames() if f.camera != TICK_CAMERA]
    cam = w.cameras_true[[c.name for c in w.cameras_true].index("e-low")]
    P_W = (w.T_W_R[:3, :3] @ plant.led_positions_m.T).T + w.T_W_R[:3, 3]
    uv_all = np.asarray(cam.project(P_W)[0]).reshape(-1, 2)
    d = [np.linalg.norm(f.blobs.uv[:, None, :] - uv_all[None], axis=2).min(axis=1).max() for f in frames]
    assert max(d[:2] + d[4:]) < 1e-6 and min(d[2:4]) > 5.0  # moved off every LED
    src = TwinFrames(w, ["e-low"], 1.0)
    src.corrupt("e-low", START + dt.timedelta(seconds=2), START + dt.timedelta(seconds=3), how="blank")
    assert [len(f.blobs.uv) for f in src.frames() if f.camera != TICK_CAMERA][1:4] == [len(frames[1].blobs.uv), 0, len(frames[3].blobs.uv)]
    w.gust(START + dt.timedelta(seconds=5), START + dt.timedelta(seconds=10), 22.0)
    r = TwinWeather(w)
    assert r.wind(START + dt.timedelta(seconds=6)).speed_m_s == pytest.approx(22.0)
    assert r.wind(START + dt.timedelta(seconds=11)).speed_m_s < 15.0


def test_weather_is_the_twins_wind(plant):
    w = world(plant, wind=WindSpec(mean_m_s=8.0))
    r = TwinWeather(w).wind(START + dt.timedelta(seconds=7))
    v = w.wind_W[1]  # the sample at 5 s is in force at 7 s
    assert r.speed_m_s == pytest.approx(np.hypot(v[0], v[1]))
    back = -r.speed_m_s * np.array([np.sin(r.direction_rad), np.cos(r.direction_rad)])  # blows away from it
    np.testing.assert_allclose(back, v[:2], atol=1e-12)

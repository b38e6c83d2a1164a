"""The tracking controller on an abstract plant: the receiver sits where commanded plus an offset."""

import numpy as np
import pytest

from cabletrack.control.controller import Measurement, TrackingController, axis_error_vector
from cabletrack.optics.aim import pose_from_center_axis
from cabletrack.control.safety import stow_pose
from cabletrack.geometry import R_from_rvec


def _target(plant):
    return pose_from_center_axis(np.array(plant.receiver.stow_position_m) + [1.0, 0.5, 2.0], [0.2, -0.1, 1.0])


def _meas(T_cmd, d_pos, d_rot=np.zeros(3), sigma=0.002):
    T = T_cmd.copy()
    T[:3, 3] += d_pos
    T[:3, :3] = R_from_rvec(d_rot) @ T[:3, :3]
    return Measurement(True, T, np.diag([1e-8] * 3 + [sigma ** 2] * 3))


def _run(ctrl, target, d_pos, d_rot, steps, dt=5.0, meas_fn=None):
    meas = None
    for k in range(steps):
        cmd = ctrl.step(k * dt, target, True, meas, np.zeros(3))
        meas = _meas(cmd.T_cmd, d_pos, d_rot) if meas_fn is None else meas_fn(k, cmd)
    return cmd, meas


def test_integral_action_removes_a_static_offset(mosaic):
    ctrl = TrackingController(mosaic, check_lengths=False)
    target = _target(mosaic)
    d = np.array([0.03, -0.02, 0.04])
    d_rot = np.array([0.004, -0.003, 0.0])
    cmd, meas = _run(ctrl, target, d, d_rot, 200)
    # equilibrium of the loop: the commanded pose offsets the plant's error exactly
    assert np.linalg.norm(meas.T_W_R[:3, 3] - target[:3, 3]) < 1e-4
    assert np.allclose(cmd.correction[:3], -d, atol=1e-4)
    assert axis_error_vector(meas.T_W_R[:3, 2], target[:3, 2]) == pytest.approx(np.zeros(3), abs=1e-5)


def test_open_loop_keeps_the_offset(mosaic):
    ctrl = TrackingController(mosaic, closed_loop=False, check_lengths=False)
    target = _target(mosaic)
    d = np.array([0.03, -0.02, 0.04])
    cmd, meas = _run(ctrl, target, d, np.zeros(3), 120)
    assert np.allclose(meas.T_W_R[:3, 3] - target[:3, 3], d, atol=1e-9)
    assert np.all(cmd.correction == 0)


def test_anti_windup_bounds_the_correction(mosaic):
    ctrl = TrackingController(mosaic, check_lengths=False)
    target = _target(mosaic)
    d = np.array([0.0, 0.0, 1.2 * mosaic.controller.max_correction_m])  # more than the loop may correct
    cmd, meas = _run(ctrl, target, d, np.zeros(3), 400)
    # beyond the gate at first: re-acquired after consistent poses, then saturated
    assert np.linalg.norm(meas.T_W_R[:3, 3] - target[:3, 3]) == pytest.approx(0.2 * mosaic.controller.max_correction_m, rel=1e-6)
    assert np.linalg.norm(cmd.correction[:3]) == pytest.approx(mosaic.controller.max_correction_m, rel=1e-9)
    assert np.linalg.norm(ctrl.I_p) <= mosaic.controller.max_correction_m + 1e-12


def test_gating_rejects_far_invalid_and_uncertain_poses(mosaic):
    ctrl = TrackingController(mosaic, check_lengths=False)
    target = _target(mosaic)
    _run(ctrl, target, np.zeros(3), np.zeros(3), 80)  # settled on target
    c0 = ctrl.c.copy()
    gate = mosaic.controller.gate_position_m
    t = 80 * 5.0
    far = _meas(ctrl.T_cmd, np.array([0, 0, 2 * gate]))
    cmd = ctrl.step(t, target, True, far, np.zeros(3))
    assert not cmd.measurement_used and np.allclose(cmd.correction, c0)
    assert any(e.kind == "measurement-missing" for e in cmd.events)
    noisy = _meas(ctrl.T_cmd, np.zeros(3), sigma=3 * mosaic.controller.max_measurement_sigma_m)
    assert not ctrl.step(t + 5, target, True, noisy, np.zeros(3)).measurement_used
    bad = Measurement(False, np.full((4, 4), np.nan), None, "too few LEDs")
    assert not ctrl.step(t + 10, target, True, bad, np.zeros(3)).measurement_used
    cmd = ctrl.step(t + 15, target, True, _meas(ctrl.T_cmd, np.zeros(3)), np.zeros(3))
    assert cmd.measurement_used
    assert any(e.kind == "measurement-back" for e in cmd.events)


def test_rate_limits_bound_the_cable_speed(mosaic):
    ctrl = TrackingController(mosaic, closed_loop=False, check_lengths=False)
    far = pose_from_center_axis(np.array(mosaic.receiver.stow_position_m) + [4.0, -3.0, 4.0], [0.5, 0.3, 1.0])
    dt = 5.0
    prev = ctrl.lengths.copy()
    limited = []
    for k in range(60):
        cmd = ctrl.step(k * dt, far, True, None, np.zeros(3))
        v = np.abs(cmd.lengths_m - prev) / dt
        assert v.max() <= mosaic.winch.max_speed_m_s * 1.02  # linearised scaling: within 2 %
        prev = cmd.lengths_m.copy()
        limited.append(cmd.rate_limited)
    assert limited[0] and not limited[-1]
    assert np.linalg.norm(cmd.T_cmd[:3, 3] - far[:3, 3]) < 1e-9


def test_wind_stow_and_resume(mosaic):
    ctrl = TrackingController(mosaic, closed_loop=False, check_lengths=False, wind_resume_s=60)
    target = _target(mosaic)
    design = mosaic.site.design_wind_m_s
    modes, kinds = [], []
    for k in range(60):
        w = 1.3 * design if 10 <= k < 14 else 0.3 * design
        cmd = ctrl.step(k * 5.0, target, True, None, np.array([w, 0.0, 0.0]))
        modes.append(cmd.mode)
        kinds += [e.kind for e in cmd.events]
    assert modes[9] == "track" and modes[10] == "stow"
    # calm from step 14: 60 s later (12 steps) it tracks again
    assert modes[14 + 11] == "stow" and modes[14 + 12] == "track"
    assert kinds.count("stow-wind") == 1 and kinds.count("resume-wind") == 1


def test_sunset_stows(mosaic):
    ctrl = TrackingController(mosaic, closed_loop=False, check_lengths=False)
    for k in range(200):
        cmd = ctrl.step(k * 5.0, _target(mosaic), False, None, np.zeros(3))
    assert cmd.mode == "stow"
    assert np.allclose(cmd.T_cmd, stow_pose(mosaic), atol=1e-9)


def test_axis_error_vector_is_the_smallest_rotation():
    a = np.array([0.0, 0.0, 1.0])
    b = np.array([np.sin(0.1), 0.0, np.cos(0.1)])
    v = axis_error_vector(a, b)
    assert np.allclose(v, [0.0, 0.1, 0.0], atol=1e-15)
    assert np.allclose(R_from_rvec(v) @ a, b)


def test_tension_guard_acts_only_outside_its_band_and_in_the_null_space(mosaic):
    """The winches' tension loop: tensions inside [tension_min + margin/2, tension_max] are left alone;
    a cable below the band is raised into it by a change that carries the same load (A dt = 0, so the
    receiver does not move), and the others change as little as that allows."""
    ctrl = TrackingController(mosaic)  # the nominal model: control.nominal_model's catenary
    model = ctrl.model
    assert model.kinematics == "catenary"
    T = ctrl.T_cmd
    ik = model.ik(T, ctrl.force_W)
    A = model.wrench_matrix(T)
    t = ik.tensions
    assert np.array_equal(ctrl.tension_setpoint(A, t), t)
    floor = mosaic.cable.tension_min_n + 0.5 * model.tension_margin_n
    # push cable 0 below the band along a null-space direction (the same load, redistributed)
    _, _, Vt = np.linalg.svd(A)
    n = Vt[6:].T @ (Vt[6:] @ np.eye(len(t))[0])
    low = t - (t[0] - (floor - 200.0)) / n[0] * n
    assert low[0] < floor and np.allclose(A @ low, A @ t, atol=1e-6 * np.abs(t).max())
    t_set = ctrl.tension_setpoint(A, low)
    assert t_set.min() >= floor - 1e-6
    assert np.allclose(A @ t_set, A @ low, atol=1e-6 * np.abs(t).max())
    assert t_set[0] == pytest.approx(floor, abs=1.0)  # raised just to the band, not further
    # and the loop pays the cable in: a shorter commanded length for the slack one
    before = ctrl.delta.copy()
    ctrl.regulate_tensions(low)
    assert ctrl.delta[0] < before[0]


def test_tension_excitation_turns_in_the_null_space(mosaic):
    """With TensionExcitation the commanded tensions turn around the null space while the commanded
    pose stays the target: the nominal model's FK of the commanded lengths is the target to 0.1 mm,
    every planned tension within the plant's bounds, the largest change reaching the amplitude after
    the ramp, and the wrench of the change is zero."""
    from cabletrack.control.controller import TensionExcitation
    from cabletrack.control.nominal import nominal_model

    ex = TensionExcitation(amplitude_n=1500.0, period_s=120.0, ramp_s=20.0)
    ctrl = TrackingController(mosaic, closed_loop=False, check_lengths=False, excitation=ex)
    target = _target(mosaic)
    ref = nominal_model(mosaic)
    lo, hi = mosaic.cable.tension_min_n, mosaic.cable.tension_max_n
    changes = []
    for k in range(200):
        cmd = ctrl.step(k * 5.0, target, True, None, np.zeros(3))
        if cmd.rate_limited:
            continue
        assert lo <= cmd.tensions_n.min() and cmd.tensions_n.max() <= hi
        changes.append(cmd.tension_change_n)
        if k % 6 == 0:
            fk, info = ref.fk(cmd.lengths_m, np.zeros(3), cmd.T_cmd)
            assert info.converged and np.linalg.norm(fk.T_W_R[:3, 3] - target[:3, 3]) < 1e-4
    changes = np.array(changes)
    assert len(changes) > 50
    assert np.abs(changes[-24:]).max() == pytest.approx(1500.0, rel=0.05)
    ref.ik(target, np.zeros(3))
    A = ref.wrench_matrix(target)
    assert np.abs(A[:3] @ changes[-24:].T).max() < 0.05 * 1500.0  # force balance of the change
    # one turn: the change comes back (period 120 s = 24 steps)
    assert np.abs(changes[-1] - changes[-25]).max() < 0.05 * 1500.0
    # off: no change at all, the lengths are the plain IK's
    plain = TrackingController(mosaic, closed_loop=False, check_lengths=False)
    for k in range(3):
        c2 = plain.step(k * 5.0, target, True, None, np.zeros(3))
    assert np.all(c2.tension_change_n == 0)


def test_tension_excitation_validates(mosaic):
    from cabletrack.control.controller import TensionExcitation

    for bad in (dict(amplitude_n=0), dict(amplitude_n=float("nan")), dict(period_s=-1), dict(ramp_s=-2)):
        with pytest.raises(ValueError, match="excitation"):
            TensionExcitation(**bad)
    with pytest.raises(ValueError, match="half the cables' tension range"):
        TrackingController(mosaic, excitation=TensionExcitation(amplitude_n=20000.0))

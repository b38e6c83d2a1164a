"""Online self-calibration: the controller swaps models without a jump of the drums (and, when the new
model is the plant itself, its integral correction goes to zero); the identifier takes a better fit and
refuses one that is no better or outside the build tolerances."""

import numpy as np
import pandas as pd
import pytest

from cabletrack.cdpr.identify import Identification, identified_model, parameter_names
from cabletrack.control import Measurement, OnlineIdentificationConfig, OnlineIdentifier, TrackingController
from cabletrack.control.nominal import nominal_model
from cabletrack.control.safety import stow_pose
from cabletrack.optics import trajectory

COV = np.eye(6) * 1e-10  # a near-perfect measurement (well within the gate)


def _ident(plant, estimate):
    names, units = parameter_names(plant, "rigid")
    p = len(names)
    return Identification(names, units, np.asarray(estimate, float), np.eye(p), np.ones(p), np.ones(p),
                          np.ones(p), [], {})


def _aim(plant):
    times = pd.date_range("2026-06-21T11:00Z", periods=80, freq="30s")
    return trajectory(plant, times, trackable_only=True)[1].T_W_R


def _plant_model(mosaic):
    """The "true" plant: the nominal one with every cable's homing 1.5 to -2 mm off and two exits moved
    (straight steel cables: 1 mm of rope is about 400 N, so the winches' tension loop runs too)."""
    m = len(mosaic.cables)
    x = np.zeros((m, 7))
    x[:, 5] = np.linspace(0.0015, -0.002, m)
    x[0, :3], x[5, :3] = [0.005, -0.003, 0.0], [0.0, 0.004, -0.005]
    home = nominal_model(mosaic, "straight").ik(stow_pose(mosaic), np.zeros(3)).unstretched_lengths
    return identified_model(mosaic, _ident(mosaic, x.ravel()), kinematics="straight", home_lengths_m=home)


def _track(ctrl, plant_model, aims, t0=0.0):
    """Closed loop on plant_model (the measurement is its equilibrium at the commanded lengths)."""
    meas, T_prior, cells, out = None, ctrl.T_cmd, None, []
    for k, T in enumerate(aims):
        cmd = ctrl.step(t0 + 30.0 * k, T, True, meas, np.zeros(3), cells)
        res, info = plant_model.fk(cmd.lengths_m, np.zeros(3), T_prior)
        assert info.converged, info.reason
        cells = res.tensions
        T_prior = res.T_W_R
        meas = Measurement(True, res.T_W_R, COV)
        out.append((cmd.lengths_m.copy(), np.linalg.norm(res.T_W_R[:3, 3] - T[:3, 3])))
    return out


def test_swap_to_the_plant_itself_keeps_the_drums_and_empties_the_integral(mosaic):
    aims = _aim(mosaic)
    truth = _plant_model(mosaic)
    ctrl = TrackingController(mosaic, check_lengths=False, model=nominal_model(mosaic, "straight"))
    for _ in range(60):  # leave stow and slew onto the first aim
        ctrl.step(ctrl.t_last + 30.0 if ctrl.t_last is not None else 0.0, aims[0], True, None, np.zeros(3))
    run = _track(ctrl, truth, aims[:40], t0=ctrl.t_last + 30.0)
    assert run[-1][1] < 2e-4  # the loop has learned the nominal model's offset ...
    I_before = np.linalg.norm(ctrl.I_p)
    assert I_before > 1e-3  # ... in its integral (a millimetre and more)
    L_before = ctrl.lengths + ctrl.delta
    assert ctrl.replace_model(_plant_model(mosaic))
    np.testing.assert_allclose(ctrl.lengths + ctrl.delta, L_before, atol=1e-12)  # the drums do not move
    assert np.linalg.norm(ctrl.I_p) < 0.05 * I_before, ctrl.I_p  # the new model is the plant: nothing left
    after = _track(ctrl, truth, aims[40:], t0=ctrl.t_last + 30.0)
    step_before, step_after = run[-1][0] - run[-2][0], after[0][0] - run[-1][0]  # 30 s of sun: ~15 mm
    assert np.abs(step_after - step_before).max() < 1e-3  # the swap adds no jump to the step
    assert max(e for _, e in after) < 5e-4


def test_swap_keeps_the_spin_the_new_model_sees(mosaic):
    """A model whose exits are the plant's turned by 5 mrad about the receiver's axis puts the held
    lengths at a spin about 5 mrad off: after the swap the commands keep that spin (spin_rad), so at
    a target that stays put the drums stay where they are; commanding the old spin would turn them by
    centimetres in one step (as seen on the twin's live run before spin_rad: 20 mm)."""
    from cabletrack.geometry import R_from_rvec

    aims = _aim(mosaic)
    ctrl = TrackingController(mosaic, check_lengths=False, model=nominal_model(mosaic, "straight"))
    for k in range(60):
        ctrl.step(30.0 * k, aims[0], True, None, np.zeros(3))
    held = ctrl.step(ctrl.t_last + 30.0, aims[0], True, None, np.zeros(3)).lengths_m
    c, a = ctrl.T_cmd[:3, 3], ctrl.T_cmd[:3, 2]
    eps = 5e-3
    x = np.zeros((len(mosaic.cables), 7))
    x[:, :3] = (mosaic.exit_points_m - c) @ (R_from_rvec(eps * a) - np.eye(3)).T
    home = nominal_model(mosaic, "straight").ik(stow_pose(mosaic), np.zeros(3)).unstretched_lengths
    turned = identified_model(mosaic, _ident(mosaic, x.ravel()), kinematics="straight", home_lengths_m=home)
    assert ctrl.replace_model(turned)
    assert abs(ctrl.spin_rad - eps) < 0.2 * eps, ctrl.spin_rad
    after = ctrl.step(ctrl.t_last + 30.0, aims[0], True, None, np.zeros(3)).lengths_m
    assert np.abs(after - held).max() < 1e-4, np.abs(after - held).max()
    ctrl.spin_rad = 0.0  # the check has teeth: the old spin again turns the drums by 5 mm
    again = ctrl.step(ctrl.t_last + 30.0, aims[0], True, None, np.zeros(3)).lengths_m
    assert np.abs(again - held).max() > 3e-3, np.abs(again - held).max()


def test_swap_to_the_same_model_changes_nothing(mosaic):
    aims = _aim(mosaic)
    ctrl = TrackingController(mosaic, check_lengths=False, model=nominal_model(mosaic, "straight"))
    for k in range(60):
        ctrl.step(30.0 * k, aims[0], True, None, np.zeros(3))
    T, I = ctrl.T_cmd.copy(), ctrl.I_p.copy()
    assert ctrl.replace_model(nominal_model(mosaic, "straight"))
    np.testing.assert_allclose(ctrl.T_cmd, T, atol=1e-7)
    np.testing.assert_allclose(ctrl.I_p, I, atol=1e-7)
    np.testing.assert_allclose(ctrl.delta, 0.0, atol=1e-7)


def _identifier_with_samples(mosaic, plant_model, aims, **cfg):
    home = nominal_model(mosaic, "straight").ik(stow_pose(mosaic), np.zeros(3)).unstretched_lengths
    online = OnlineIdentifier(mosaic, "straight", "rigid", OnlineIdentificationConfig(**cfg), home_lengths_m=home)
    nominal = nominal_model(mosaic, "straight")
    rng = np.random.default_rng(0)
    for k, T in enumerate(aims):
        T = T.copy()
        T[:3, 3] += rng.uniform(-0.5, 0.5, 3)  # a richer set of cable directions than one path
        ik = nominal.ik(T, np.zeros(3))
        res, _ = plant_model.fk(ik.unstretched_lengths, np.zeros(3), T)  # where the plant goes for them
        online.offer(60.0 * k, 60.0, res.T_W_R, np.eye(6) * 1e-8, ik.unstretched_lengths, ik.tensions, np.nan)
    return online


def test_the_identifier_takes_a_better_fit_and_refuses_a_worse_one(mosaic):
    aims = _aim(mosaic)[::2]
    online = _identifier_with_samples(mosaic, _plant_model(mosaic), aims, every_s=1200.0, sample_every_s=60.0,
                                      min_samples=20, max_samples=40)
    assert online.n_samples == len(aims) and online.due()
    upd = online.fit()
    assert upd.accepted and upd.model is not None, upd.reason
    assert upd.rms_after_mm < 0.05 * upd.rms_before_mm  # the homing offsets and exits explain the lengths
    assert not online.due()  # the next fit after every_s more of tracking
    again = online.fit()  # the same samples: no better than the model just taken
    assert not again.accepted and "no better" in again.reason
    strict = _identifier_with_samples(mosaic, _plant_model(mosaic), aims, every_s=1200.0, min_samples=20,
                                      max_samples=40, max_prior_sigmas=0.1)
    upd = strict.fit()  # a 2 mm homing offset is 0.2 of the prior's 10 mm: above 0.1 sigma, refused
    assert not upd.accepted and "prior sigmas" in upd.reason


def test_config_is_checked():
    with pytest.raises(ValueError, match="every_s"):
        OnlineIdentificationConfig(every_s=0)
    with pytest.raises(ValueError, match="min_samples"):
        OnlineIdentificationConfig(min_samples=10, max_samples=5)


def test_the_open_loop_goes_where_the_new_model_puts_the_target(mosaic):
    """Without a correction to move, the open loop's error is the model's: a swap to the plant's own
    model takes the receiver onto the target (within the winches' rate limits)."""
    aims = _aim(mosaic)
    truth = _plant_model(mosaic)
    ctrl = TrackingController(mosaic, closed_loop=False, check_lengths=False, model=nominal_model(mosaic, "straight"))
    for k in range(60):
        ctrl.step(30.0 * k, aims[0], True, None, np.zeros(3))
    before = _track(ctrl, truth, aims[:20], t0=ctrl.t_last + 30.0)
    assert before[-1][1] > 1e-3  # the nominal model's error: a millimetre and more
    assert ctrl.replace_model(_plant_model(mosaic))
    after = _track(ctrl, truth, aims[20:40], t0=ctrl.t_last + 30.0)
    assert after[-1][1] < 1e-4

"""sim.identification: samples from a simulated run match the twin's true plant within their sigmas."""

import numpy as np
import pandas as pd

from cabletrack.cdpr.identify import _Problem, TensionNoise
from cabletrack.sim.identification import samples_from_run, true_parameters
from cabletrack.sim.runner import run_day


def test_run_samples_fit_the_true_plant(mosaic):
    """A short closed-loop run (straight cables, compliant towers, seed 4): the true parameters explain
    the recorded lengths within their noise (the conventions of homing, drum, heat and load cells agree
    with the twin's), the nominal ones do not."""
    r = run_day(mosaic, start=pd.Timestamp("2026-06-21 11:00", tz="Europe/Madrid"), duration_s=60, seed=4,
                kinematics="straight", towers="compliant")
    s, idx = samples_from_run(mosaic, r.arrays, r.settings)
    assert len(idx) >= 10
    theta, true = true_parameters(mosaic, r.settings, r.times)
    assert np.allclose(theta[:56].reshape(8, 7)[:, :3], true.exit_offsets_m)
    pr = _Problem(mosaic, s, "straight", "compliant", TensionNoise(), 2e-4, 4)
    z_true = pr.residuals(theta)
    z_nominal = pr.residuals(np.zeros_like(theta))
    assert np.sqrt(np.mean(z_true ** 2)) < 2.0
    assert np.sqrt(np.mean(z_nominal ** 2)) > 5 * np.sqrt(np.mean(z_true ** 2))


def test_identified_model_with_the_truth_lands_the_open_loop(mosaic):
    """The open loop of a controller with the twin's true parameters (cdpr.identify.identified_model)
    lands the receiver far closer than the nominal one (straight cables, compliant towers, seed 4)."""
    from cabletrack.cdpr.identify import Identification, identified_model, parameter_names
    from cabletrack.control.nominal import nominal_model
    from cabletrack.control.safety import stow_pose

    start = pd.Timestamp("2026-06-21 11:00", tz="Europe/Madrid")
    kw = dict(start=start, duration_s=60, seed=4, kinematics="straight", towers="compliant", closed_loop=False)
    r0 = run_day(mosaic, **kw)
    theta, true = true_parameters(mosaic, r0.settings, r0.times)
    names, units = parameter_names(mosaic, "compliant")
    ident = Identification(names, units, theta, np.zeros((len(theta),) * 2), np.zeros(len(theta)),
                           np.zeros(len(theta)), np.zeros(len(theta)), [])
    home = nominal_model(mosaic, "straight", towers="compliant").ik(stow_pose(mosaic), np.zeros(3)).unstretched_lengths
    model = identified_model(mosaic, ident, kinematics="straight", towers="compliant", home_lengths_m=home)
    r1 = run_day(mosaic, controller_model=model, **kw)
    e0, e1 = r0.summary()["position_error_p95_m"], r1.summary()["position_error_p95_m"]
    # measured: 19.1 -> 7.8 mm; what is left is what identify does not estimate (the hoses' forces, +-30 %,
    # and the cables' heat, which the controller does not know)
    assert e1 < 0.5 * e0, (e0, e1)
    assert r1.settings["controller_model"] == "mosaic-30m (identified)"


def test_sweep_and_excitation_in_the_run_and_its_samples(mosaic):
    """A calibration sweep of 2 poses (120 s each) before a 7 min window, with the tension excitation
    (straight cables, seed 4, 30 s steps): the sweep's steps are mode 'calib' aimed at its poses, out
    of the tracking figures; the excitation changes the planned tensions while tracking and not while
    stowed; the true tensions stay within the plant's bounds; the samples take both phases, thinned
    separately."""
    from cabletrack.control.controller import TensionExcitation
    from cabletrack.optics import trajectory
    from cabletrack.sim.runner import CalibrationSweep

    _, a = trajectory(mosaic, pd.DatetimeIndex(["2026-12-21T10:00Z", "2026-12-21T13:00Z"]), trackable_only=True)
    sweep = CalibrationSweep(a.T_W_R, hold_s=120.0)
    r = run_day(mosaic, start=pd.Timestamp("2026-06-21 11:00", tz="Europe/Madrid"), duration_s=420, seed=4,
                step_s=30.0, kinematics="straight", excitation=TensionExcitation(1500.0, 300.0, ramp_s=60.0),
                calibration=sweep)
    A = r.arrays
    assert list(A["mode"][:8]) == ["calib"] * 8 and np.all(A["mode"][8:] != "calib")
    assert np.allclose(A["target_center_m"][:4], a.center_m[0]) and np.allclose(A["target_center_m"][4:8], a.center_m[1])
    assert r.times[8] == pd.Timestamp("2026-06-21 11:00", tz="Europe/Madrid")
    s = r.summary()
    assert s["calibration_steps"] == 8 and s["tracking_steps"] <= len(A["mode"]) - 8
    assert r.settings["excitation"]["amplitude_n"] == 1500.0 and r.settings["calibration"]["poses"] == 2
    track = A["mode"] == "track"
    assert np.abs(A["tension_change_n"][track]).max() > 500
    assert np.all(A["tension_change_n"][A["mode"] == "stow"] == 0)
    assert A["tensions_n"].min() >= mosaic.cable.tension_min_n and A["tensions_n"].max() <= mosaic.cable.tension_max_n
    smp, idx = samples_from_run(mosaic, A, r.settings, max_samples=5, max_calibration_samples=3)
    assert np.sum(A["mode"][idx] == "calib") == 3 and np.sum(A["mode"][idx] == "track") == 5

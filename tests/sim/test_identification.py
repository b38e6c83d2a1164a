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

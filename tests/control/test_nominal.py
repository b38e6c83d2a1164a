"""The controller's nominal model: the one place that chooses it, and the margin its plan keeps."""

import numpy as np
import pandas as pd
import pytest

from cabletrack.cdpr.model import CableRobotModel
from cabletrack.cdpr.statics import load_wrench
from cabletrack.control.nominal import nominal_model
from cabletrack.optics import trajectory


def _aim_pose(plant, when, tz):
    _, a = trajectory(plant, pd.DatetimeIndex([pd.Timestamp(when, tz=tz)]), trackable_only=False)
    return a.T_W_R[0]


def test_nominal_catenary_model_plans_tensions_with_a_margin(mosaic):
    """A low-sun aim pose (2026-06-21 19:00 local): cdpr's distribution holds a cable at tension_min;
    the nominal model (catenary by default) plans every tension at least tension_min above it, and its
    tension-loop compliance is the catenary's (larger than Hooke's L0 / EA: sag adds to stretch)."""
    T = _aim_pose(mosaic, "2026-06-21 19:00", mosaic.site.timezone)
    tmin = mosaic.cable.tension_min_n
    plain = CableRobotModel(mosaic).ik(T, np.zeros(3))
    assert plain.feasible and plain.tensions.min() == pytest.approx(tmin, abs=1.0)
    m = nominal_model(mosaic)
    assert m.kinematics == "catenary" and m.tension_margin_n == tmin
    ik = m.ik(T, np.zeros(3))
    assert ik.feasible and ik.tensions.min() >= 2 * tmin - 1.0
    c = m.compliance(T, ik.unstretched_lengths)
    assert np.all(c > ik.unstretched_lengths / m.ea)


def test_nominal_straight_model_keeps_the_margin_and_balances_the_load(mosaic):
    """The straight mode's margin: where its plain distribution sits at tension_min (a low-sun aim
    pose), the nominal model plans every tension at least tension_min above it and still balances
    cdpr's load wrench (A t + w = 0 with A the chords from the pulley exits)."""
    T = _aim_pose(mosaic, "2026-06-21 19:00", mosaic.site.timezone)
    tmin = mosaic.cable.tension_min_n
    plain = CableRobotModel(mosaic, kinematics="straight").ik(T, np.zeros(3))
    assert plain.feasible and plain.tensions.min() == pytest.approx(tmin, abs=1.0)
    m = nominal_model(mosaic, "straight")
    ik = m.ik(T, np.zeros(3))
    A = m.wrench_matrix(T)
    assert ik.feasible and ik.tensions.min() >= 2 * tmin - 1.0
    assert np.linalg.norm(A @ ik.tensions + load_wrench(mosaic, T)) < 1e-6 * ik.tensions.sum()


def test_unknown_kinematics_raises(mosaic):
    with pytest.raises(ValueError, match="catenary"):
        nominal_model(mosaic, "rigid")

"""The controller's cable robot model: IK/FK round trips, the analytic stiffness, loads and drag."""

import numpy as np
import pandas as pd
import pytest

from cabletrack.control.plant_model import (GRAVITY_M_S2, CableRobotModel, Loads, _perturb, air_density,
                                            pose_from_center_axis, wind_drag)
from cabletrack.control.safety import stow_pose


def _poses(plant, n=5, seed=3):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c = np.array(plant.receiver.stow_position_m) + rng.uniform(-2, 2, 3) * [1, 1, 0.5] + [0, 0, 2]
        a = np.array([0, 0, 1.0]) + rng.uniform(-0.4, 0.4, 3) * [1, 1, 0]
        out.append(pose_from_center_axis(c, a))
    return out


def test_ik_then_fk_returns_the_pose(mosaic):
    m = CableRobotModel(mosaic)
    loads = Loads.from_plant(mosaic, force_W=[80.0, -40.0, 0.0])
    for T in _poses(mosaic):
        ik = m.ik(T, loads)
        assert not ik.reason.startswith("no tensions")
        prior = _perturb(T, np.array([0.01, -0.01, 0.005, 0.05, -0.03, 0.02]))
        fk = m.fk(ik.lengths_m, loads, prior)
        assert fk.converged, fk.reason
        assert np.linalg.norm(fk.T_W_R[:3, 3] - T[:3, 3]) < 1e-6
        assert np.linalg.norm(fk.T_W_R[:3, :3] - T[:3, :3]) < 1e-6
        assert np.allclose(fk.tensions_n, ik.tensions_n, rtol=1e-5, atol=1e-3)


def test_stiffness_matches_central_differences(mosaic):
    m = CableRobotModel(mosaic)
    loads = Loads.from_plant(mosaic, force_W=[50.0, 20.0, 0.0])
    T = _poses(mosaic, 1, seed=7)[0]
    L0 = m.ik(T, loads).lengths_m * (1 + 2e-4)  # not at equilibrium: the load terms count too
    K = m.stiffness(T, L0, loads)
    J = np.zeros((6, 6))
    h = 1e-6
    for j in range(6):
        dx = np.zeros(6)
        dx[j] = h
        J[:, j] = (m._residual(_perturb(T, dx), L0, loads)[0] - m._residual(_perturb(T, -dx), L0, loads)[0]) / (2 * h)
    assert np.abs(K + J).max() < 1e-6 * np.abs(K).max()


def test_small_load_moves_the_receiver_as_the_stiffness_says(mosaic):
    m = CableRobotModel(mosaic)
    loads = Loads.from_plant(mosaic)
    T = stow_pose(mosaic)
    L0 = m.ik(T, loads).lengths_m
    f = np.array([30.0, -20.0, 10.0])
    fk = m.fk(L0, loads.with_force(f), T)
    K = m.stiffness(T, L0, loads)
    dx = np.linalg.solve(K, np.concatenate([f, np.zeros(3)]))
    assert np.allclose(fk.T_W_R[:3, 3] - T[:3, 3], dx[3:], rtol=1e-2, atol=1e-9)


def test_loads_wrench_is_the_weight_and_its_moment(mosaic):
    loads = Loads(600.0, np.array([0.0, 0.1, 0.0]))
    T = stow_pose(mosaic)
    w = loads.wrench(T)
    g = 600.0 * GRAVITY_M_S2
    assert np.allclose(w[:3], [0, 0, -g])
    assert np.allclose(w[3:], np.cross([0, 0.1, 0], [0, 0, -g]))  # r x F


def test_wind_drag_cross_flow(mosaic):
    r = mosaic.receiver
    T = stow_pose(mosaic)  # axis vertical
    v = np.array([10.0, 0.0, 0.0])
    f = wind_drag(mosaic, T, v)
    expected = 0.5 * air_density(mosaic.site) * r.drag_coefficient * r.diameter_m * r.length_m * 100.0
    assert f[0] == pytest.approx(expected, rel=1e-12) and abs(f[1]) < 1e-12
    # along the axis only the end face drags (no cross flow)
    end = 0.5 * air_density(mosaic.site) * r.drag_coefficient * np.pi * r.diameter_m ** 2 / 4 * 100.0
    assert np.allclose(wind_drag(mosaic, T, [0.0, 0.0, 10.0]), [0.0, 0.0, end])
    # 1.2 kg/m^3 is the textbook sea-level value; 420 m and 13 C give a little less.
    assert 1.1 < air_density(mosaic.site) < 1.2


def test_model_needs_cables(lab):
    with pytest.raises(ValueError, match="no cables"):
        CableRobotModel(lab)


def test_catenary_adapter_round_trip_and_sag_lengthens_less(mosaic):
    """cdpr's catenary behind the same interface: IK then FK returns the pose; with sag and pulleys the
    paid-out lengths differ from the straight ones by centimetres, not metres."""
    from cabletrack.control.plant_model import CatenaryRobotModel

    cat, straight = CatenaryRobotModel(mosaic), CableRobotModel(mosaic)
    loads = Loads.from_plant(mosaic, force_W=[40.0, 0.0, 0.0])
    T = _poses(mosaic, 1, seed=2)[0]
    ik = cat.ik(T, loads)
    assert ik.feasible, ik.reason
    fk = cat.fk(ik.lengths_m, loads, _perturb(T, np.array([0.0, 0.0, 0.0, 0.02, -0.01, 0.01])))
    assert fk.converged, fk.reason
    assert np.linalg.norm(fk.T_W_R[:3, 3] - T[:3, 3]) < 1e-5
    d = ik.lengths_m - straight.ik(T, loads).lengths_m
    assert np.all(np.abs(d) < 0.5)


def test_nominal_catenary_model_plans_tensions_with_a_margin(mosaic):
    """A low-sun aim pose (2026-06-21 19:00 local): cdpr's distribution holds a cable at tension_min;
    the controller's nominal model plans every tension at least tension_min above it, and its
    tension-loop compliance is the catenary's (larger than Hooke's L0 / EA: sag adds to stretch)."""
    from cabletrack.control.plant_model import CatenaryRobotModel, nominal_catenary_model
    from cabletrack.optics import trajectory

    times = pd.DatetimeIndex([pd.Timestamp("2026-06-21 19:00", tz=mosaic.site.timezone)])
    _, a = trajectory(mosaic, times, trackable_only=False)
    T = a.T_W_R[0]
    loads = Loads.from_plant(mosaic)
    tmin = mosaic.cable.tension_min_n
    plain = CatenaryRobotModel(mosaic).ik(T, loads)
    assert plain.feasible and plain.tensions_n.min() == pytest.approx(tmin, abs=1.0)
    m = nominal_catenary_model(mosaic)
    ik = m.ik(T, loads)
    assert ik.feasible and ik.tensions_n.min() >= 2 * tmin - 1.0
    c = m.compliance(T, ik.lengths_m)
    assert np.all(c > ik.lengths_m / m.ea)
    with pytest.raises(ValueError, match="tension_margin_n"):
        CatenaryRobotModel(mosaic, tension_margin_n=-1.0)


def test_margin_falls_back_to_the_plants_bounds(mosaic):
    """A margin that cannot be kept (a 500 N band under tension_max) is a preference, not a limit: the
    IK plans within the plant's own bounds instead, the same plan as without the margin."""
    from cabletrack.control.plant_model import CatenaryRobotModel

    T = stow_pose(mosaic)
    loads = Loads.from_plant(mosaic)
    cab = mosaic.cable
    plain = CatenaryRobotModel(mosaic).ik(T, loads)
    tight = CatenaryRobotModel(mosaic, tension_margin_n=cab.tension_max_n - cab.tension_min_n - 500.0).ik(T, loads)
    assert plain.feasible and tight.feasible
    assert np.allclose(tight.lengths_m, plain.lengths_m, atol=1e-6)
    assert cab.tension_min_n - 1.0 <= tight.tensions_n.min() and tight.tensions_n.max() <= cab.tension_max_n + 1.0


def test_straight_model_margin_and_its_fallback(mosaic):
    """The straight model's margin: where the plain distribution sits at tension_min (a morning aim
    pose, 2026-08-31 09:00 local), the nominal model plans every tension at least tension_min above it
    and still balances the loads; a margin that cannot be kept falls back to the bounds."""
    from cabletrack.control.plant_model import nominal_straight_model
    from cabletrack.optics import trajectory

    loads = Loads.from_plant(mosaic)
    tmin, tmax = mosaic.cable.tension_min_n, mosaic.cable.tension_max_n
    _, a = trajectory(mosaic, pd.DatetimeIndex([pd.Timestamp("2026-08-31 07:00", tz="UTC")]), trackable_only=False)
    T = a.T_W_R[0]
    plain = CableRobotModel(mosaic).ik(T, loads)
    assert plain.feasible and plain.tensions_n.min() == pytest.approx(tmin, abs=1.0)
    m = nominal_straight_model(mosaic)
    ik = m.ik(T, loads)
    A = m.wrench_matrix(T)
    assert ik.feasible and ik.tensions_n.min() >= 2 * tmin - 1.0
    assert np.linalg.norm(A @ ik.tensions_n + loads.wrench(T)) < 1.0
    tight = CableRobotModel(mosaic, tension_margin_n=tmax - tmin - 500.0).ik(T, loads)
    assert tight.feasible and tight.tensions_n.min() >= tmin - 1e-6
    assert np.linalg.norm(A @ tight.tensions_n + loads.wrench(T)) < 1.0
    with pytest.raises(ValueError, match="tension_margin_n"):
        CableRobotModel(mosaic, tension_margin_n=tmax)

"""Workspace: wrench feasibility under wind, linearised vs exact, and the preset's year trajectory."""

import numpy as np

from cabletrack.cdpr import inverse_kinematics, wrench_feasible
from cabletrack.cdpr.workspace import spin_pose, wind_directions
from cabletrack.optics import year_trajectory


def test_wind_directions_unit_and_spread():
    d = wind_directions(16)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0) and np.allclose(d[:, 2], 0.0)
    assert np.allclose(d[0], [0, 1, 0]) and np.allclose(d[4], [1, 0, 0], atol=1e-12)


def test_linearised_wind_check_matches_exact_ik(mosaic):
    _, a = year_trajectory(mosaic, step="29h")
    T = a.T_W_R[::6][:12]
    lin = wrench_feasible(mosaic, T, n_directions=6)
    ex = wrench_feasible(mosaic, T, n_directions=6, exact=True)
    assert np.array_equal(lin.feasible, ex.feasible)
    assert np.allclose(lin.tension_max_n, ex.tension_max_n, rtol=1e-2)  # second-order in the wind's tension change
    # the exact check equals IK by hand for every direction
    k = int(np.argmax(ex.tension_max_n))
    v = mosaic.site.design_wind_m_s * np.sqrt(1 / np.cos(np.pi / 6))
    best = max(inverse_kinematics(mosaic, T[k], wind_velocity=v * d).tension_exit.max() for d in wind_directions(6))
    assert np.isclose(max(best, ex.ik.tension_exit[k].max()), ex.tension_max_n[k], rtol=1e-9)


def test_pose_near_a_tower_is_infeasible_with_reason(mosaic):
    T = np.eye(4)
    T[:3, 3] = [13.0, 14.0, 17.0]  # next to the north-east tower, high up
    r = wrench_feasible(mosaic, T[None], n_directions=4)
    assert not r.feasible[0] and r.reason[0] != ""


def test_year_trajectory_of_preset_is_feasible(mosaic):
    """The regression for the preset's design (the full year check: `cabletrack cdpr workspace`)."""
    _, a = year_trajectory(mosaic, step="15min")
    T = a.T_W_R[::97]  # a spread sample of the 13052 poses
    r = wrench_feasible(mosaic, T, n_directions=8)
    assert r.feasible.all(), r.reason[~r.feasible][:3]
    assert r.length_max_m.max() <= mosaic.cable.length_max_m and r.length_min_m.min() >= mosaic.cable.length_min_m


def test_spin_pose_turns_about_own_axis():
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])
    S = spin_pose(T, 0.3)
    assert np.allclose(S[:3, 2], T[:3, 2]) and np.isclose(S[:3, 0] @ T[:3, 0], np.cos(0.3))


def test_prestress_capacity_is_the_highest_floor_that_is_feasible(mosaic):
    from cabletrack.cdpr.workspace import prestress_capacity
    from cabletrack.plant import plant_from_dict

    _, a = year_trajectory(mosaic, step="29h")
    T = a.T_W_R[::40][:4]
    r = prestress_capacity(mosaic, T)
    assert np.all(np.isfinite(r.capacity_n)) and np.all(r.capacity_n >= mosaic.cable.tension_min_n)

    def feasible_with_floor(k, floor):  # independent of the floor argument: a plant with that tension_min
        d = mosaic.model_dump()
        d["cable"]["tension_min_n"] = float(floor)
        return bool(inverse_kinematics(plant_from_dict(d), T[k]).feasible)

    for k, c in enumerate(r.capacity_n):
        assert feasible_with_floor(k, c)
        assert c > 0.5 * mosaic.cable.tension_max_n - 2 * r.resolution_n or not feasible_with_floor(k, c + 2 * r.resolution_n)
        assert r.tensions_n[k].min() >= c - 1e-6


def test_prestress_capacity_is_nan_where_tension_min_cannot_be_kept(mosaic):
    from cabletrack.cdpr.workspace import prestress_capacity

    T = np.eye(4)
    T[:3, 3] = np.asarray(mosaic.cables[0].exit_m) + np.array([0.5, 0.5, -1.5])  # beside a tower top
    r = prestress_capacity(mosaic, T[None])
    assert np.isnan(r.capacity_n[0])

"""The twin's true plant: error distributions, thermal elongation, wind, drag through the FK."""

import numpy as np
import pandas as pd
import pytest

from cabletrack import cdpr
from cabletrack.cdpr.model import CableRobotModel
from cabletrack.control.safety import stow_pose
from cabletrack.sim.twin import TruePlant, TwinErrors, WindSpec, cable_temperature_c, wind_series


def test_errors_follow_their_stated_bounds_and_the_seed(mosaic):
    e = TwinErrors()
    a = TruePlant(mosaic, e, np.random.default_rng(5))
    b = TruePlant(mosaic, e, np.random.default_rng(5))
    assert np.array_equal(a.exit_points_m, b.exit_points_m) and np.array_equal(a.ea_n, b.ea_n)
    assert np.all(np.linalg.norm(a.exit_offsets_m, axis=1) <= e.exit_point_max_m)
    assert np.all(np.abs(a.ea_n / mosaic.cable.ea_n - 1) <= e.ea_rel)
    assert np.all(np.abs(a.drum_radius_m / mosaic.winch.drum_radius_m - 1) <= e.drum_radius_rel)
    assert np.all(np.abs(a.linear_mass_kg_per_m / mosaic.cable.linear_mass_kg_per_m - 1) <= e.linear_mass_rel)
    # camera centres moved by a few mm, orientations by about 0.1 mrad
    c_true = np.array([-T[:3, :3].T @ T[:3, 3] for T in a.camera_T_C_W])
    c_cal = np.array([-T[:3, :3].T @ T[:3, 3] for T in a.camera_T_C_W_calibrated])
    d = np.linalg.norm(c_true - c_cal, axis=1)
    assert np.all(d < 6 * e.camera_position_sigma_m) and np.all(d > 0)


def test_exact_twin_is_the_nominal_plant(mosaic):
    t = TruePlant(mosaic, TwinErrors.none(), np.random.default_rng(0))
    L = np.linspace(10, 30, len(mosaic.cables))
    assert np.allclose(t.true_lengths(L, mosaic.site.temperature_c), L, rtol=0, atol=1e-12)
    assert np.allclose(t.exit_points_m, mosaic.exit_points_m)
    assert np.allclose(t.camera_T_C_W, t.camera_T_C_W_calibrated, atol=1e-12)


def test_thermal_elongation(mosaic):
    t = TruePlant(mosaic, TwinErrors.none(), np.random.default_rng(0))
    L = np.full(len(mosaic.cables), 25.0)
    hot = t.true_lengths(L, mosaic.site.temperature_c + 20.0)
    assert np.allclose(hot, 25.0 * (1 + mosaic.cable.thermal_expansion_per_k * 20.0), rtol=1e-14)


def test_drum_radius_error_grows_with_travel_from_home(mosaic):
    e = TwinErrors(0, 0, 0, 0.002, 0, 0, 0, 0, 0, 0.0)
    t = TruePlant(mosaic, e, np.random.default_rng(1))
    home = t.home_lengths_m
    assert np.allclose(t.true_lengths(home, mosaic.site.temperature_c), home, atol=1e-12)
    moved = t.true_lengths(home + 5.0, mosaic.site.temperature_c) - home
    assert np.allclose(moved, 5.0 * t.drum_radius_m / mosaic.winch.drum_radius_m, rtol=1e-12)


def test_daily_temperature_peaks_mid_afternoon(mosaic):
    times = pd.date_range("2026-06-21 00:00", periods=24 * 12, freq="5min", tz="UTC")
    T = cable_temperature_c(mosaic, times, TwinErrors())
    peak = times[np.argmax(T)]
    solar_hour = (peak.hour + peak.minute / 60 + mosaic.site.longitude_deg / 15) % 24
    assert abs(solar_hour - 15.0) < 0.1
    assert T.max() - T.min() == pytest.approx(2 * TwinErrors().temperature_amplitude_k, rel=1e-3)


def test_wind_statistics_and_correlation():
    spec = WindSpec(mean_m_s=8.0, direction_deg=270.0, turbulence_intensity=0.2, length_scale_m=80.0)
    t = np.arange(0, 200000, 2.0)
    w = wind_series(spec, t, np.random.default_rng(11))
    # from the west: blows toward +x
    along = w[:, 0]
    assert along.mean() == pytest.approx(8.0, rel=0.03)
    assert along.std() == pytest.approx(0.2 * 8.0, rel=0.05)
    assert w[:, 1].std() == pytest.approx(0.8 * 0.2 * 8.0, rel=0.05)
    # autocorrelation of an OU process at lag tau = L/U is exp(-1)
    x = along - along.mean()
    lag = int(round(80.0 / 8.0 / 2.0))
    rho = np.dot(x[:-lag], x[lag:]) / np.dot(x, x)
    assert rho == pytest.approx(np.exp(-1), abs=0.03)
    assert np.allclose(w[:, 2], 0.0)


def test_calm_twin_without_errors_holds_the_commanded_pose(mosaic):
    t = TruePlant(mosaic, TwinErrors.none(), np.random.default_rng(0), kinematics="straight")
    T = stow_pose(mosaic)
    L = CableRobotModel(mosaic, kinematics="straight").ik(T, np.zeros(3)).unstretched_lengths
    res, info, f = t.settle(L, mosaic.site.temperature_c, np.zeros(3), T)
    assert info.converged and np.allclose(f, 0)
    assert np.linalg.norm(res.T_W_R[:3, 3] - T[:3, 3]) < 1e-7


def test_wind_displaces_the_receiver_as_the_stiffness_says(mosaic):
    t = TruePlant(mosaic, TwinErrors.none(), np.random.default_rng(0), kinematics="straight")
    T = stow_pose(mosaic)
    L = CableRobotModel(mosaic, kinematics="straight").ik(T, np.zeros(3)).unstretched_lengths
    wind = np.array([6.0, 0.0, 0.0])
    res, info, f = t.settle(L, mosaic.site.temperature_c, wind, T)
    assert info.converged
    dx = cdpr.stiffness(mosaic, T, L, model="elastic").displacement(force_n=f)
    assert np.allclose(res.T_W_R[:3, 3] - T[:3, 3], dx[3:], rtol=2e-2, atol=1e-8)
    assert res.T_W_R[0, 3] > T[0, 3]  # pushed downwind


def test_catenary_twin_keeps_each_cables_ea_and_linear_mass(mosaic):
    """The default (catenary) true plant: lengths from cdpr's IK with the twin's own per-cable EA and
    linear mass hold the pose; the same pose's lengths for the nominal rope (one EA, one mass) do not."""
    e = TwinErrors(0, 0.2, 0.1, 0, 0, 0, 0, 0, 0, 0.0)  # only the ropes differ
    t = TruePlant(mosaic, e, np.random.default_rng(3))
    assert t.kinematics == "catenary"
    assert np.ptp(t.ea_n) > 0.05 * mosaic.cable.ea_n and np.ptp(t.linear_mass_kg_per_m) > 0
    T = stow_pose(mosaic)
    T[:3, 3] += [1.0, 2.0, 1.0]
    L = cdpr.inverse_kinematics(mosaic, T, ea_n=t.ea_n, linear_mass_kg_per_m=t.linear_mass_kg_per_m).unstretched_lengths
    res, info, _ = t.settle(L, mosaic.site.temperature_c, np.zeros(3), T)
    assert info.converged and np.linalg.norm(res.T_W_R[:3, 3] - T[:3, 3]) < 1e-6
    L_nominal = cdpr.inverse_kinematics(mosaic, T).unstretched_lengths
    res, info, _ = t.settle(L_nominal, mosaic.site.temperature_c, np.zeros(3), T)
    assert info.converged and np.linalg.norm(res.T_W_R[:3, 3] - T[:3, 3]) > 1e-4


def test_bad_error_sizes_raise():
    with pytest.raises(ValueError, match="ea_rel"):
        TwinErrors(ea_rel=-0.1)
    with pytest.raises(ValueError, match="turbulence_intensity"):
        WindSpec(turbulence_intensity=1.5)


def test_compliant_towers_are_drawn_last_and_scaled(mosaic):
    rigid = TruePlant(mosaic, TwinErrors(), np.random.default_rng(7))
    soft = TruePlant(mosaic, TwinErrors(), np.random.default_rng(7), towers="compliant")
    # the other errors of the seed are the same
    assert np.array_equal(rigid.exit_points_m, soft.exit_points_m) and np.array_equal(rigid.ea_n, soft.ea_n)
    assert np.array_equal(rigid.homing_offset_m, soft.homing_offset_m)
    assert np.all(rigid.tower_stiffness == 1.0) and "towers" not in rigid.summary()
    k = soft.tower_stiffness
    assert np.all(np.abs(k - 1) <= 0.2) and np.any(k != 1)
    for t, t0, f in zip(soft.true_plant.towers, mosaic.towers, k):
        assert t.structure.bending_stiffness_n_m2 == pytest.approx(f * t0.structure.bending_stiffness_n_m2)
    assert soft.model.towers == "compliant" and soft.summary()["towers"] == "compliant"
    with pytest.raises(ValueError, match="towers must be"):
        TruePlant(mosaic, TwinErrors(), np.random.default_rng(7), towers="soft")

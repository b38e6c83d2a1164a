"""Winch drums: ideal (one radius) and layered (the radius grows by the pitch per layer)."""

import numpy as np
import pytest

from cabletrack.cdpr.drum import Drum, drum_from_plant
from cabletrack.cdpr.geometry import drum_angles, robot_from_plant


def test_ideal_drum_is_length_over_radius(mosaic):
    robot = robot_from_plant(mosaic).with_(drum=None)
    L = np.linspace(5.0, 35.0, 7)
    assert np.array_equal(drum_angles(robot, L), L / mosaic.winch.drum_radius_m)
    d = Drum(radius_m=0.15, length_max_m=35.0)
    assert np.array_equal(d.angle_from_length(L), L / 0.15)


def test_layered_drum_by_hand(mosaic):
    d = drum_from_plant(mosaic)  # 20 turns per layer, 13.9 mm pitch, 3 dead turns, 35 m
    r0, r1 = 0.15, 0.15 + 0.0139
    stored = 2 * np.pi * r0 * 3 + 35.0  # rope on the drum at L = 0
    outer = stored - 2 * np.pi * r0 * 20  # on the second layer
    # the first `outer` metres come off the second layer, the rest off the first
    assert d.angle_from_length(outer) == pytest.approx(outer / r1, rel=1e-12)
    assert d.angle_from_length(35.0) == pytest.approx(outer / r1 + (35.0 - outer) / r0, rel=1e-12)
    assert d.effective_radius(outer - 1.0) == pytest.approx(r1)
    assert d.effective_radius(outer + 1.0) == pytest.approx(r0)


def test_layered_drum_round_trip_and_slope(mosaic):
    d = drum_from_plant(mosaic)
    L = np.linspace(0.0, 35.0, 301)
    assert np.allclose(d.length_from_angle(d.angle_from_length(L)), L, atol=1e-12)
    h = 1e-6
    slope = (d.angle_from_length(L + h) - d.angle_from_length(L - h)) / (2 * h)
    away = np.abs(L - (2 * np.pi * 0.15 * 3 + 35.0 - 2 * np.pi * 0.15 * 20)) > 1e-3
    assert np.allclose(slope[away], 1.0 / d.effective_radius(L[away]), rtol=1e-6)
    assert np.all(np.diff(d.angle_from_length(L)) > 0)


def test_ik_reports_layered_drum_angles(mosaic):
    from cabletrack.cdpr import inverse_kinematics

    T = np.eye(4)
    T[:3, 3] = mosaic.receiver.stow_position_m
    r = inverse_kinematics(mosaic, T, model="elastic")
    assert np.allclose(r.drum_angles, drum_from_plant(mosaic).angle_from_length(r.unstretched_lengths))

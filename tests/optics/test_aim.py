import numpy as np
import pytest

from cabletrack.optics import aim, day_trajectory, year_trajectory
from cabletrack.plant import plant_from_dict
from cabletrack.sun import sun_vector_from_angles


def test_aim_pose_lies_on_the_focal_line(mosaic):
    s = sun_vector_from_angles(np.radians([100, 180, 260, 0]), np.radians([30, 70, 50, 90]))
    a = aim(mosaic, s)
    c = np.array(mosaic.mirror.curvature_center_m)
    np.testing.assert_allclose(a.T_W_R[:, :3, 2], s, atol=1e-12)  # +z_R along the sun vector
    np.testing.assert_allclose(a.T_W_R[:, :3, 3], a.center_m)
    # The centre is on the line through C along -s, on the side away from the sun.
    t_center = np.einsum("ni,ni->n", c - a.center_m, s)
    np.testing.assert_allclose(np.cross(c - a.center_m, s), 0, atol=1e-12)
    np.testing.assert_allclose(t_center, mosaic.aim.top_distance_m + mosaic.receiver.length_m / 2)
    np.testing.assert_allclose(np.linalg.norm(a.sun_end_m - c, axis=1), mosaic.aim.top_distance_m)
    assert a.trackable.all()


def test_spin_is_continuous_at_the_zenith(mosaic):
    # Smallest rotation from vertical: no flip of x_R when the sun crosses the zenith.
    el = np.radians(89.999)
    s = sun_vector_from_angles(np.radians([0.0, 180.0]), [el, el])
    a = aim(mosaic, s)
    assert np.dot(a.T_W_R[0, :3, 0], a.T_W_R[1, :3, 0]) > 0.999999


def test_untrackable_reasons(mosaic):
    s = sun_vector_from_angles(np.radians([90, 90, 180]), np.radians([-5, 10, 60]))
    a = aim(mosaic, s)
    assert list(a.trackable) == [False, False, True]
    assert "below the horizon" in a.reason[0]
    assert "below the 15 deg minimum" in a.reason[1]
    assert a.reason[2] == ""


def test_outside_working_volume_is_reported(mosaic):
    data = mosaic.model_dump()
    data["workspace"] = {"min_m": [-3.0, -3.0, 0.0], "max_m": [3.0, 3.0, 20.0]}
    small = plant_from_dict(data)
    a = aim(small, sun_vector_from_angles(np.radians([90.0]), np.radians([30.0])))
    assert not a.trackable[0] and a.reason[0] == "receiver outside the working volume"


def test_low_useful_fraction_is_reported(mosaic):
    data = mosaic.model_dump()
    data["aim"]["min_elevation_deg"] = 1.0
    p = plant_from_dict(data)
    a = aim(p, sun_vector_from_angles(np.radians([90.0]), np.radians([5.0])))
    assert not a.trackable[0] and "of the field within 60 deg" in a.reason[0]


def test_bad_sun_vectors_raise(mosaic):
    with pytest.raises(ValueError, match="unit"):
        aim(mosaic, [[0, 0, 2.0]])
    with pytest.raises(ValueError, match="shape"):
        aim(mosaic, [0, 1])


def test_day_and_year_trajectories(mosaic):
    times, a = day_trajectory(mosaic, "2026-06-21", "10min")
    assert a.trackable.all() and len(times) == len(a)
    assert 60 < len(times) < 90  # about 12 h above 15 degrees on the solstice at 42.6 N
    assert np.all(np.diff(times.asi8) > 0)
    # A 7 h step walks through all hours of the day over the year: a bit under half are trackable.
    times, a = year_trajectory(mosaic, "7h")
    assert a.trackable.all() and 0.3 < len(times) / (365 * 24 / 7) < 0.5

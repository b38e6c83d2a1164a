import numpy as np
import pytest

from cabletrack.geometry import (R_from_quat_xyzw, R_from_rvec, T_from_Rt, T_from_rvec_tvec, axis_angle_error, compose,
                                 invert, quat_xyzw_from_R, rotation_between, rvec_from_R, rvec_tvec_from_T, skew,
                                 transform_points)

SEED = 20261213


def random_T(rng, n):
    rv = rng.normal(size=(n, 3))
    rv *= (rng.uniform(0, np.pi - 1e-3, n) / np.linalg.norm(rv, axis=1))[:, None]
    return T_from_rvec_tvec(rv, rng.normal(scale=10, size=(n, 3)))


def test_invert_compose_round_trip():
    rng = np.random.default_rng(SEED)
    T = random_T(rng, 50)
    np.testing.assert_allclose(compose(T, invert(T)), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


def test_transform_points_matches_matrix_product():
    rng = np.random.default_rng(SEED)
    T = random_T(rng, 10)
    p = rng.normal(size=(10, 3))
    expected = np.einsum("nij,nj->ni", T, np.c_[p, np.ones(10)])[:, :3]
    np.testing.assert_allclose(transform_points(T, p), expected, atol=1e-12)


def test_rvec_and_quaternion_round_trips_near_pi_and_zero():
    rng = np.random.default_rng(SEED)
    axes = rng.normal(size=(20, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    for angle in (0.0, 1e-9, 1.0, np.pi - 1e-6):
        rv = axes * angle
        np.testing.assert_allclose(R_from_rvec(rvec_from_R(R_from_rvec(rv))), R_from_rvec(rv), atol=1e-10)
        np.testing.assert_allclose(R_from_quat_xyzw(quat_xyzw_from_R(R_from_rvec(rv))), R_from_rvec(rv), atol=1e-12)


def test_rodrigues_matches_closed_form_about_z():
    # A quarter turn about z maps x to y.
    R = R_from_rvec([0, 0, np.pi / 2])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_rvec_tvec_round_trip():
    rng = np.random.default_rng(SEED)
    T = random_T(rng, 5)
    rv, tv = rvec_tvec_from_T(T)
    np.testing.assert_allclose(T_from_rvec_tvec(rv, tv), T, atol=1e-12)


def test_skew_is_cross_product():
    rng = np.random.default_rng(SEED)
    a, b = rng.normal(size=(2, 7, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", skew(a), b), np.cross(a, b), atol=1e-14)


@pytest.mark.parametrize("b", [[0, 0, 1], [1, 0, 0], [0.3, -0.4, 0.866], [0, 0, -1], [1e-13, 0, -1]])
def test_rotation_between_maps_a_to_b_including_antiparallel(b):
    b = np.array(b, float) / np.linalg.norm(b)
    R = rotation_between([0, 0, 1.0], b)
    np.testing.assert_allclose(R @ [0, 0, 1.0], b, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_axis_angle_error_small_and_large():
    assert axis_angle_error([1, 0, 0], [np.cos(1e-8), np.sin(1e-8), 0]) == pytest.approx(1e-8, rel=1e-6)
    assert axis_angle_error([1, 0, 0], [-1, 1e-9, 0]) == pytest.approx(np.pi, abs=1e-8)


def test_shape_errors_name_the_shape():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        transform_points(np.eye(4), [1, 2])
    with pytest.raises(ValueError, match="4, 4"):
        invert(np.eye(3))
    with pytest.raises(ValueError):
        T_from_Rt(np.eye(2), [0, 0, 0])


def test_cross_matches_numpy_and_broadcasts():
    from cabletrack.geometry import cross

    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(5, 8, 3)), rng.normal(size=(8, 3))
    np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=0, atol=1e-14)
    ex, ey, ez = np.eye(3)
    np.testing.assert_array_equal(cross(ex, ey), ez)  # right-handed
    assert cross([1.0, 2.0, 3.0], [[0.0, 0.0, 1.0]]).shape == (1, 3)

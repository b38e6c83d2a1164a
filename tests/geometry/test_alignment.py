"""Umeyama / Kabsch: exact at zero noise, a rotation also for reflected data, degenerate sets reported."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cabletrack.geometry import kabsch, umeyama


def _truth(rng, batch=()):
    R = Rotation.random(int(np.prod(batch, dtype=int)), random_state=rng).as_matrix().reshape(*batch, 3, 3)
    s = rng.uniform(0.2, 5.0, batch)
    t = rng.normal(scale=10.0, size=(*batch, 3))
    return s, R, t


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_known_similarity_exactly(seed):
    rng = np.random.default_rng(seed)
    s, R, t = _truth(rng, (5,))
    src = rng.normal(size=(5, 7, 3))
    dst = s[:, None, None] * np.einsum("bij,bkj->bki", R, src) + t[:, None]
    s2, R2, t2 = umeyama(src, dst)
    np.testing.assert_allclose(s2, s, rtol=1e-12)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-10)
    # a single set gives a float scale; the rigid fit of rigidly moved points is exact too
    s1, R1, t1 = umeyama(src[0], dst[0])
    assert isinstance(s1, float) and s1 == pytest.approx(s[0], rel=1e-12)
    Rk, tk = kabsch(src[0], src[0] @ R[0].T + t[0])
    np.testing.assert_allclose(Rk, R[0], atol=1e-12)
    np.testing.assert_allclose(tk, t[0], atol=1e-10)


def test_with_scale_false_keeps_unit_scale():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(6, 3))
    s, R, t = umeyama(src, 2.0 * src, with_scale=False)
    assert s == 1.0 and np.allclose(R, np.eye(3), atol=1e-12)


def test_reflection_gives_a_rotation():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(8, 3))
    _, R, _ = umeyama(src, src * [1, 1, -1])  # a mirror image: no rotation reproduces it
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    # planar points: the mirror x -> -x equals a half turn about y, which Eq. 39 must find exactly
    P = np.c_[rng.normal(size=(6, 2)), np.zeros(6)]
    s, R, t = umeyama(P, P * [-1, 1, 1])
    np.testing.assert_allclose(R, np.diag([-1.0, 1.0, -1.0]), atol=1e-12)
    assert s == pytest.approx(1.0, rel=1e-12) and np.allclose(t, 0, atol=1e-12)


def test_collinear_points_raise_or_give_nan():
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0]) + [4.0, 5.0, 6.0]
    with pytest.raises(ValueError, match="one line"):
        umeyama(line, line + 1.0)
    with pytest.raises(ValueError, match="one line"):
        kabsch(np.zeros((4, 3)), np.zeros((4, 3)))
    rng = np.random.default_rng(5)
    good = rng.normal(size=(5, 3))
    src = np.stack([good, line])
    s, R, t = umeyama(src, src + 1.0, degenerate="nan")
    assert np.isfinite(s[0]) and np.all(np.isfinite(R[0])) and np.all(np.isfinite(t[0]))
    assert np.isnan(s[1]) and np.all(np.isnan(R[1])) and np.all(np.isnan(t[1]))
    # 'ignore' returns the SVD's rotation (a rotation, just not determined about the line)
    _, R, _ = umeyama(line, line + 1.0, degenerate="ignore")
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_bad_shapes_and_options_raise():
    with pytest.raises(ValueError, match="n >= 3"):
        umeyama(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="n >= 3"):
        umeyama(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="degenerate must be one of"):
        umeyama(np.eye(3), np.eye(3), degenerate="warn")

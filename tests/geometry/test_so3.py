"""SO(3) helpers: exp against scipy's rotation vectors, exp/log round trip, left Jacobian vs central differences."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cabletrack.geometry import exp_so3, left_jacobian_so3, log_so3

VECTORS = [[0.0, 0.0, 0.0], [1e-9, -2e-9, 0.5e-9], [3e-7, 0.0, -2e-7], [0.3, -1.2, 0.5], [0.0, 0.0, 3.0],
           [2.0, 1.0, -1.5]]


@pytest.mark.parametrize("w", VECTORS)
def test_exp_matches_scipy_and_round_trips(w):
    w = np.array(w)
    R = exp_so3(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(log_so3(R), w, atol=1e-12)
    # the vectorised path gives the same
    np.testing.assert_allclose(exp_so3(np.stack([w, w]))[1], R, atol=1e-15)


def test_exp_batched_near_zero_is_orthonormal():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(50, 3))
    w = u / np.linalg.norm(u, axis=1, keepdims=True) * np.geomspace(1e-10, 3, 50)[:, None]  # angles below pi
    R = exp_so3(w)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(log_so3(R), w, atol=1e-12)


@pytest.mark.parametrize("w", VECTORS)
def test_left_jacobian_central_differences(w):
    """exp(w + d) exp(w)^T = exp([J_l(w) d]x) to first order, column by column."""
    w = np.array(w)
    J = left_jacobian_so3(w)
    h = 1e-6
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        num = (log_so3(exp_so3(w + d) @ exp_so3(w).T) - log_so3(exp_so3(w - d) @ exp_so3(w).T)) / (2 * h)
        np.testing.assert_allclose(num, J[:, i], atol=1e-8)

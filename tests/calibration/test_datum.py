"""Datum: Umeyama fit (exact, covariance vs Monte Carlo), world poses and their propagated
uncertainty, wand + ground, reference CSV."""

import numpy as np
import pytest

from cabletrack.calibration.datum import (Similarity, apply_similarity_to_poses, fit_similarity, network_to_world,
                                          similarity_from_wand_and_ground, umeyama)
from cabletrack.geometry.transforms import R_from_rvec, rvec_from_R


def _random_sim(rng):
    return float(rng.uniform(0.5, 5.0)), R_from_rvec(rng.normal(size=3)), rng.normal(size=3) * 10


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_umeyama_exact(seed):
    rng = np.random.default_rng(seed)
    s, R, t = _random_sim(rng)
    src = rng.normal(size=(6, 3))
    dst = s * src @ R.T + t
    s2, R2, t2 = umeyama(src, dst)
    assert s2 == pytest.approx(s, rel=1e-12)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-10)
    # a reflection in the data must still give a rotation (Umeyama's Eq. 39)
    s3, R3, _ = umeyama(src, dst * [1, 1, -1])
    assert np.linalg.det(R3) == pytest.approx(1.0)


def test_fit_similarity_covariance_monte_carlo():
    rng = np.random.default_rng(4)
    s, R, t = 2.0, R_from_rvec([0.1, -0.4, 0.7]), np.array([1.0, 2.0, 3.0])
    src = rng.uniform(-5, 5, (8, 3))
    sigma = 0.01
    draws = []
    cov = None
    for k in range(400):
        dst = s * src @ R.T + t + rng.normal(scale=sigma, size=src.shape)
        if cov is None:
            cov = fit_similarity(src, dst, sigma_dst_m=sigma).cov
        s2, R2, t2 = umeyama(src, dst)
        draws.append(np.concatenate([rvec_from_R(R2 @ R.T), t2, [np.log(s2 / s)]]))
    draws = np.array(draws)
    ratio = draws.std(axis=0) / np.sqrt(np.diag(cov))
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio


def test_network_to_world_exact_and_gauge_free():
    """Cameras in a network frame (arbitrary similarity) come back to W exactly; the uncertainty
    from the survey alone matches a Monte Carlo over survey noise."""
    rng = np.random.default_rng(9)
    n_cam = 4
    rv_W = rng.normal(size=(n_cam, 3))
    C_W = rng.uniform(-20, 20, (n_cam, 3))
    tv_W = -np.einsum("nij,nj->ni", R_from_rvec(rv_W), C_W)
    targets_W = rng.uniform(-12, 12, (8, 3))
    s, R, t = _random_sim(rng)  # N -> W: X_W = s R X_N + t
    # the network frame poses: R_C_N = R_C_W R, t_C_N = (t_C_W + R_C_W t) / s
    R_CN = R_from_rvec(rv_W) @ R
    rv_N = rvec_from_R(R_CN)
    tv_N = (tv_W + np.einsum("nij,j->ni", R_from_rvec(rv_W), t)) / s
    targets_N = (targets_W - t) @ R / s
    w = network_to_world(rv_N, tv_N, targets_N, targets_W, sigma_W_m=0.002)
    np.testing.assert_allclose(w.centre_m, C_W, atol=1e-9)
    np.testing.assert_allclose(rvec_from_R(R_from_rvec(w.rvec) @ R_from_rvec(rv_W).transpose(0, 2, 1)), 0, atol=1e-12)
    # Monte Carlo over the survey noise
    errs = []
    for k in range(300):
        noisy = targets_W + rng.normal(scale=0.002, size=targets_W.shape)
        rk, tk = apply_similarity_to_poses(Similarity(*umeyama(targets_N, noisy)), rv_N, tv_N)
        errs.append(-np.einsum("nji,nj->ni", R_from_rvec(rk), tk) - C_W)
    errs = np.array(errs)
    ratio = errs.std(axis=0) / w.centre_std_m
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio


def test_wand_and_ground():
    rng = np.random.default_rng(2)
    # world: ground points at z = 0, wand of 0.5 m; network frame = a similarity of it
    G = np.concatenate([rng.uniform(-3, 3, (10, 2)), np.zeros((10, 1))], axis=1)
    a = rng.uniform(-1, 1, (20, 3)) + [0, 0, 2]
    d = rng.normal(size=(20, 3))
    b = a + 0.5 * d / np.linalg.norm(d, axis=1, keepdims=True)
    XW = np.vstack([G, a, b])
    s, R, t = 0.3, R_from_rvec([0.3, 0.2, -1.0]), np.array([1.0, -2.0, 0.5])
    XN = s * XW @ R.T + t
    pairs = np.stack([10 + np.arange(20), 30 + np.arange(20)], axis=1)
    sim = similarity_from_wand_and_ground(XN, pairs, 0.5, np.arange(10), x_toward_idx=0,
                                          up_hint_N=R @ [0, 0, 1.0])
    Y = sim.apply(XN)
    assert sim.s == pytest.approx(1 / s, rel=1e-12)
    np.testing.assert_allclose(Y[:10, 2], 0, atol=1e-9)  # ground at z = 0
    np.testing.assert_allclose(np.linalg.norm(Y[pairs[:, 0]] - Y[pairs[:, 1]], axis=1), 0.5, rtol=1e-12)
    assert np.all(Y[10:, 2] > 0)  # up is up
    # distances preserved: same shape as W up to a rigid motion
    np.testing.assert_allclose(np.linalg.norm(Y[:, None] - Y[None], axis=-1),
                               np.linalg.norm(XW[:, None] - XW[None], axis=-1), atol=1e-9)

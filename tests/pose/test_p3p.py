"""Tests of pose.kernels.p3p_batch (Grunert's P3P, compiled) on random problems with known truth."""

import numpy as np

from cabletrack.geometry.transforms import R_from_rvec


def test_compiled_p3p_recovers_random_poses():
    """2000 random poses and triangles (seed 11): the truth among the solutions of 99 % of them."""
    from cabletrack.pose.kernels import p3p_batch

    rng = np.random.default_rng(11)
    N = 2000
    P = rng.uniform(-1, 1, (N, 3, 3))
    Rt = R_from_rvec(rng.normal(0, 1, (N, 3)))
    tt = np.column_stack([rng.uniform(-1, 1, (N, 2)), rng.uniform(4, 20, N)])
    Xc = np.einsum("nij,nkj->nki", Rt, P) + tt[:, None]
    rays = Xc / np.linalg.norm(Xc, axis=-1, keepdims=True)
    R, t, src = p3p_batch(rays, P)
    assert np.all(np.bincount(src, minlength=N) <= 4)
    err = np.linalg.norm(R - Rt[src], axis=(-1, -2)) + np.linalg.norm(t - tt[src], axis=-1) / 10
    best = np.full(N, np.inf)
    np.minimum.at(best, src, err)
    assert np.mean(best < 1e-4) > 0.99, f"seed 11: {np.mean(best < 1e-4)}"
    np.testing.assert_allclose(np.einsum("hji,hjk->hik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    # every returned solution maps the points onto the rays
    Xr = np.einsum("hij,hkj->hki", R, P[src]) + t[:, None, :]
    cosang = np.sum(Xr / np.linalg.norm(Xr, axis=-1, keepdims=True) * rays[src], axis=-1)
    assert np.all(cosang > 1 - 1e-7)


def test_compiled_p3p_finds_the_double_root_of_a_head_on_view():
    """Equilateral triangle seen head-on: Grunert's u-formula is 0/0 there and the truth is a double
    root of the quartic, so it is found to about sqrt(machine epsilon), not to 1e-12."""
    from cabletrack.pose.kernels import p3p_batch

    P = np.array([[[1.0, 0, 0], [-0.5, np.sqrt(3) / 2, 0], [-0.5, -np.sqrt(3) / 2, 0]]])
    Xc = P + [0, 0, 10.0]
    rays = Xc / np.linalg.norm(Xc, axis=-1, keepdims=True)
    R, t, src = p3p_batch(rays, P)
    assert 1 <= len(R) <= 4
    assert min(np.linalg.norm(R[k] - np.eye(3)) + np.linalg.norm(t[k] - [0, 0, 10]) for k in range(len(R))) < 1e-4

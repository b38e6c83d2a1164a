"""Tests of cabletrack.pose.p3p (Grunert's P3P, vectorised) on random problems with known truth."""

import numpy as np

from cabletrack.geometry.transforms import R_from_rvec
from cabletrack.pose.p3p import p3p


def test_recovers_random_poses():
    rng = np.random.default_rng(11)
    N = 2000
    P = rng.uniform(-1, 1, (N, 3, 3))
    Rt = R_from_rvec(rng.normal(0, 1, (N, 3)))
    tt = np.column_stack([rng.uniform(-1, 1, (N, 2)), rng.uniform(4, 20, N)])
    Xc = np.einsum("nij,nkj->nki", Rt, P) + tt[:, None]
    rays = Xc / np.linalg.norm(Xc, axis=-1, keepdims=True)
    R, t, ok = p3p(rays, P)
    err = np.linalg.norm(R - Rt[:, None], axis=(-1, -2)) + np.linalg.norm(t - tt[:, None], axis=-1) / 10
    err = np.where(ok, err, np.inf).min(axis=1)
    assert np.mean(err < 1e-4) > 0.99, f"seed 11: {np.mean(err < 1e-4)}"
    # every returned solution maps the points onto the rays
    Xr = np.einsum("nsij,nkj->nski", R, P) + t[:, :, None, :]
    cosang = np.sum(Xr / np.linalg.norm(Xr, axis=-1, keepdims=True) * rays[:, None], axis=-1)
    assert np.all(cosang[ok] > 1 - 1e-8)


def test_at_most_four_solutions_and_truth_among_them():
    """Equilateral triangle seen head-on: Grunert's u-formula is 0/0 there and the truth is a double
    root of the quartic, so it is found to about sqrt(machine epsilon), not to 1e-12."""
    P = np.array([[[1.0, 0, 0], [-0.5, np.sqrt(3) / 2, 0], [-0.5, -np.sqrt(3) / 2, 0]]])
    Xc = P + [0, 0, 10.0]
    rays = Xc / np.linalg.norm(Xc, axis=-1, keepdims=True)
    R, t, ok = p3p(rays, P)
    assert 1 <= ok.sum() <= 4
    d = [np.linalg.norm(R[0, k] - np.eye(3)) + np.linalg.norm(t[0, k] - [0, 0, 10]) for k in range(4) if ok[0, k]]
    assert min(d) < 1e-4

"""Initialisation: DLT triangulation, focal self-calibration, incremental registration."""

import numpy as np
import pytest

from cabletrack.calibration.datum import umeyama
from cabletrack.calibration.initialise import focal_self_calibration, initialise_network, normalise_points, triangulate
from cabletrack.calibration.synthetic import ring_rig
from cabletrack.geometry.transforms import R_from_rvec, rvec_tvec_from_T


def _centres(rvec, tvec):
    return -np.einsum("nji,nj->ni", R_from_rvec(rvec), tvec)


def test_triangulate_exact():
    rig = ring_rig(n_cameras=4, n_points=50, seed=2)
    o = rig.obs
    xn = (o.uv - rig.K[:2, 2]) / rig.K[0, 0]
    X = triangulate(rig.T_C_W[:, :3, :3], rig.T_C_W[:, :3, 3], xn, o.point, o.cam, o.n_points)
    np.testing.assert_allclose(X, rig.X_W, atol=1e-9)


def test_normalise_points_inverts_distortion():
    from cabletrack.calibration.bundle import intrinsics_from_K
    from cabletrack.camera import CameraModel

    K = np.array([[800.0, 0, 375.5], [0, 800.0, 239.5], [0, 0, 1]])
    d = [-0.25, 0.1, 0.001, -0.002, 0.0]
    q, asp = intrinsics_from_K(K, d)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.4, 0.3, (100, 2))
    uv, _ = CameraModel("c", "pinhole", 752, 480, K, d).project_camera(np.concatenate([xy, np.ones((100, 1))], axis=1))
    np.testing.assert_allclose(normalise_points(uv, q, asp), xy, atol=1e-9)


@pytest.mark.parametrize("focal,noise,rtol", [(600.0, 0.0, 1e-4), (1200.0, 0.0, 1e-4), (800.0, 0.1, 0.06)])
def test_focal_self_calibration(focal, noise, rtol):
    """Mendonca and Cipolla's criterion: exact without noise, a few percent with 0.1 px."""
    rig = ring_rig(n_cameras=4, n_points=200, focal_px=focal, noise_px=noise, seed=4)
    f, info = focal_self_calibration(rig.obs)
    np.testing.assert_allclose(f, focal, rtol=rtol)
    assert len(info["pairs"]) == 6


@pytest.mark.parametrize("known", [True, False])
def test_initialise_network_matches_truth_up_to_similarity(known):
    rig = ring_rig(n_cameras=5, n_points=200, noise_px=0.2 if not known else 0.0, seed=6)
    init = initialise_network(rig.obs, intrinsics=rig.intrinsics if known else None)
    assert init.unplaced == [] and sorted(init.placed) == list(range(5))
    C = _centres(init.rvec, init.tvec)
    rv, tv = rvec_tvec_from_T(rig.T_C_W)
    Ct = _centres(rv, tv)
    s, R, t = umeyama(C, Ct)
    resid = np.linalg.norm(s * C @ R.T + t - Ct, axis=1)
    assert resid.max() < (1e-6 if known else 0.02) * 4.0  # ring radius 4 m
    assert init.inlier.mean() > (0.97 if known else 0.9)

"""The compiled pinhole projection (cabletrack.camera.kernels) against the one camera model
(CameraSet.project -> project_intrinsics): same pixels, validity and Jacobians, distortion included."""

import numpy as np

from cabletrack.camera import CameraModel, camera_set
from cabletrack.camera.kernels import project_points


def test_compiled_pinhole_matches_the_camera_model(cams):
    # the preset's cameras plus one with all 8 OpenCV coefficients and a skew, looking down
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.5, -0.3, 20.0]
    K = [[1500.0, 2.0, 960.0], [0.0, 1490.0, 600.0], [0.0, 0.0, 1.0]]
    odd = CameraModel("odd", "pinhole", 1920, 1200, K, [-0.2, 0.05, 1e-3, -5e-4, -0.01, 0.02, 0.003, -0.001], T)
    cs = camera_set(list(cams) + [odd])
    pin = cs.pinhole_arrays()
    assert pin is not None
    rng = np.random.default_rng(0)
    n = 3000
    ci = rng.integers(0, len(cs), n)
    pW = rng.normal(0, 10, (n, 3)) + [0, 0, 8]
    for within in (False, True):
        uv, valid, J = cs.project(ci, pW, jacobian=True, within_image=within)
        uv2, valid2, J2 = project_points(*pin, ci, pW, within, True)
        assert 0.1 * n < valid.sum() < n
        np.testing.assert_array_equal(valid2, valid)
        np.testing.assert_allclose(uv2[valid], uv[valid], rtol=0, atol=1e-9)
        np.testing.assert_allclose(J2[valid], J[valid], rtol=1e-12, atol=1e-12)
        assert np.all(np.isnan(uv2[~valid]))
    # a set with another model has no packed pinhole parameters
    fish = CameraModel("f", "fisheye", 640, 480, [[300.0, 0, 320], [0, 300.0, 240], [0, 0, 1]], [0.01, 0, 0, 0], T)
    assert camera_set([cams[0], fish]).pinhole_arrays() is None

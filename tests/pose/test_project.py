"""The pose solver's batched pinhole projection must equal cabletrack.camera's models exactly."""

import numpy as np

from cabletrack.camera import CameraModel
from cabletrack.pose._project import BatchProjector


def test_batch_equals_camera_model(cams):
    rng = np.random.default_rng(12)
    p = np.column_stack([rng.uniform(-15, 15, 400), rng.uniform(-15, 15, 400), rng.uniform(0, 20, 400)])
    ci = rng.integers(0, len(cams), 400)
    uv, valid, J = BatchProjector(cams).project(ci, p, jacobian=True, within_image=True)
    for c in range(len(cams)):
        m = ci == c
        u2, v2, J2, _ = cams[c].project(p[m], jacobians=True, within_image=True)
        np.testing.assert_array_equal(valid[m], v2)
        np.testing.assert_allclose(uv[m][v2], u2[v2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(J[m][v2], J2[v2], rtol=1e-10, atol=1e-9)
    assert valid.sum() > 100


def test_fallback_for_other_models():
    K = [[600.0, 0, 640], [0, 600.0, 480], [0, 0, 1]]
    T = np.eye(4)
    T[:3, 3] = [0, 0, 5]
    cams = [CameraModel("f", "fisheye", 1280, 960, K, [0.01, -0.002, 0.0, 0.0], T),
            CameraModel("p", "pinhole", 1280, 960, K, [-0.1, 0.02, 0, 0, 0], T)]
    bp = BatchProjector(cams)
    assert not bp.fast
    p = np.array([[0.5, 0.2, 1.0], [-1.0, 0.3, 2.0], [0.1, -0.4, 0.5]])
    ci = np.array([0, 1, 0])
    uv, valid, J = bp.project(ci, p, jacobian=True)
    u0, _, J0, _ = cams[0].project(p[[0, 2]], jacobians=True)
    np.testing.assert_allclose(uv[[0, 2]], u0)
    np.testing.assert_allclose(J[[0, 2]], J0)

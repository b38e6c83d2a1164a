"""Tests of cabletrack.calibration.validation: projection differences between two camera models."""

import numpy as np
import pytest

from cabletrack.calibration.validation import cell_centres, compare_projections, covered_cells
from cabletrack.camera import CameraModel


def test_cells_and_coverage():
    uv = cell_centres((640, 480), (4, 3))
    assert uv.shape == (3, 4, 2)
    np.testing.assert_allclose(uv[0, 0], [79.5, 79.5])       # the centre of the first 160 x 160 cell
    cov = covered_cells([np.array([[0.0, 0.0], [639.0, 479.0]])], (640, 480), (4, 3))
    assert cov.sum() == 2 and cov[0, 0] and cov[2, 3]


def test_compare_projections_of_a_shifted_principal_point():
    cam = CameraModel("t", "fisheye", 640, 480, [[190, 0, 321.1], [0, 189.5, 238.6], [0, 0, 1]],
                      [0.02, -0.005, 0.001, 0.0002])
    K = cam.K.copy()
    K[0, 2] += 1.0
    other = cam.replace(K=K)
    out = compare_projections(cam, cam, fit_rotation=False)
    assert out["max_px"] < 1e-9
    out = compare_projections(cam, other, [np.array([[10.0, 10.0], [600, 400]])])
    assert out["max_px"] == pytest.approx(1.0, abs=1e-9) and out["rms_px"] == pytest.approx(1.0, abs=1e-9)



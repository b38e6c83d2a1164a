"""The intrinsic calibration's figures: PNG files that OpenCV reads back, written atomically."""

import cv2
import pytest

from cabletrack.calibration.board import Board, detect_views
from cabletrack.calibration.intrinsic import calibrate_intrinsics
from cabletrack.camera import CameraModel
from cabletrack.report.calibration_plots import plot_coverage, plot_residuals
from cabletrack.sim.calibration_images import RenderSettings, render_calibration_set

BOARD = Board("chessboard", 9, 6, 0.03)
CAM = CameraModel("t", "pinhole", 640, 480, [[520, 0, 322.3], [0, 518, 241.7], [0, 0, 1]],
                  [-0.28, 0.09, 0.0008, -0.0005, -0.012])


@pytest.fixture(scope="module")
def result():
    views = render_calibration_set(CAM, BOARD, 6, RenderSettings(noise_sigma=2.0), seed=3)
    det, _, size = detect_views([(f"v{i}", v.image) for i, v in enumerate(views)], BOARD)
    return calibrate_intrinsics(det, BOARD, "pinhole", size, cross_validate=False)[0]


@pytest.mark.parametrize("fn", [plot_coverage, plot_residuals])
def test_plot_writes_a_png(result, fn, tmp_path):
    p = fn(result, tmp_path / "plot.png")
    img = cv2.imread(str(p))
    assert img is not None and img.shape[0] > 100
    assert sorted(q.name for q in tmp_path.iterdir()) == ["plot.png"]  # no temporary left behind


def test_stability_plot_writes_a_png(tmp_path):
    import numpy as np

    from cabletrack.calibration.stability import StabilityResult
    from cabletrack.report.calibration_plots import plot_stability

    res = StabilityResult(["a", "b"], [None, None], np.array([20.0, 50.0]), np.array([0.0, 0.3]),
                          np.array([0.0, 0.05]), np.array([0.0, 0.1]), np.array([0.0, 0.02]), np.array([10, 10]),
                          {"camera": "cam1"})
    p = plot_stability(res, tmp_path / "st.png")
    img = cv2.imread(str(p))
    assert img is not None and img.shape[1] > 100
    assert sorted(q.name for q in tmp_path.iterdir()) == ["st.png"]

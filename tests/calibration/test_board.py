"""Board geometry and the detection of chessboards and dot grids in images."""

import json
from pathlib import Path

import cv2
import numpy as np

from cabletrack.calibration.board import Board, detect_pattern

DATA = Path(__file__).resolve().parents[1] / "data" / "calibration"


def test_regression_dot_grid_in_a_dim_corner():
    """tests/data/calibration/circles_dark_corner.png: with OpenCV's default blob thresholds one dot
    vanished and a stray point took its place; every dot is now found, in order, within 0.1 px."""
    d = json.loads((DATA / "circles_dark_corner.json").read_text())
    img = cv2.imread(str(DATA / "circles_dark_corner.png"), cv2.IMREAD_GRAYSCALE)
    pts, why = detect_pattern(img, Board("circles", *d["pattern"], 0.03))
    assert pts is not None, why
    truth = np.array(d["points_px"])
    err = min((pts - truth, pts[::-1] - truth), key=lambda e: np.abs(e).max())
    assert np.max(np.linalg.norm(err, axis=1)) < 0.1

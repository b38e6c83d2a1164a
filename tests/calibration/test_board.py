"""Board geometry and the detection of chessboards and dot grids in images."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from cabletrack.calibration.board import (CONSISTENCY_TOL, Board, _right_handed, detect_pattern, detect_pattern_info,
                                          detect_views, dot_area_limits_px, grid_consistency, local_contrast)
from cabletrack.calibration.intrinsic import calibrate_intrinsics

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


# ---------------------------------------------------------------------------- real photographs
# ../shared/data/dot-grid-photos/SOURCE.md: OpenCV 4 defaults on all 25 views (findCirclesGrid, then
# calibrateCamera with 5 coefficients): 25 of 25 found, rms 0.069 px, fx 523.4, fy 524.1, cx 329.0, cy 262.5
OPENCV_PHOTOS = {"fx": 523.4, "fy": 524.1, "cx": 329.0, "cy": 262.5}
PHOTO_BOARD = Board("acircles", 4, 11, 0.02)


def _photos(shared_data):
    files = sorted((shared_data / "dot-grid-photos").glob("*.jpg"))
    if len(files) != 25:
        pytest.skip(f"dot-grid-photos: expected 25 photos, found {len(files)}")
    return files


def test_real_photos_calibrate_as_opencv_does(shared_data):
    views, rejected, size = detect_views([(f.name, f) for f in _photos(shared_data)], PHOTO_BOARD)
    assert len(views) >= 24, rejected
    res, _ = calibrate_intrinsics(views, PHOTO_BOARD, "pinhole", size, rejected=rejected)
    assert len(res.views_used) >= 24, res.views_rejected
    p = dict(zip(res.parameter_names, res.parameters))
    assert abs(p["fx"] / OPENCV_PHOTOS["fx"] - 1) < 0.005 and abs(p["fy"] / OPENCV_PHOTOS["fy"] - 1) < 0.005, p
    assert abs(p["cx"] - OPENCV_PHOTOS["cx"]) < 3 and abs(p["cy"] - OPENCV_PHOTOS["cy"]) < 3, p
    assert res.rms_px < 0.15
    cv = res.cross_validation
    assert cv["done"] and np.isfinite(cv["rms_px_covered"])


def _glare(img, grid, strength):
    """A bright Gaussian spot (sigma 0.6 x the in-row dot pitch) halfway from
    the grid's centre to its first dot, pulling the grey levels ``strength`` of the way to white."""
    yy, xx = np.mgrid[:img.shape[0], :img.shape[1]]
    c = 0.5 * (grid.mean(axis=0) + grid[0])
    s = 0.6 * np.linalg.norm(grid[1] - grid[0])
    g = np.exp(-((xx - c[0]) ** 2 + (yy - c[1]) ** 2) / (2 * s * s))
    return np.clip(img + (255.0 - img) * strength * g, 0, 255).astype(np.uint8)


def _hand(img, grid):
    """A dark half-plane (15 % of the grey) over the card's corner beyond the last dot."""
    yy, xx = np.mgrid[:img.shape[0], :img.shape[1]]
    ctr = grid.mean(axis=0)
    u = (grid[-1] - ctr) / np.linalg.norm(grid[-1] - ctr)
    beyond = (xx - ctr[0]) * u[0] + (yy - ctr[1]) * u[1] > np.linalg.norm(grid[-1] - ctr) + 0.3 * np.linalg.norm(
        grid[1] - grid[0])
    out = img.copy()
    out[beyond] = (0.15 * img[beyond]).astype(np.uint8)
    return out


DEGRADE = {
    "glare-75": lambda img, g: _glare(img, g, 0.75),
    "glare-90": lambda img, g: _glare(img, g, 0.9),
    "hand": _hand,
    "blur-1.5px": lambda img, g: cv2.GaussianBlur(img, (0, 0), 1.5),
    "dark-25%": lambda img, g: np.clip(img * 0.25, 0, 255).astype(np.uint8),
    "low-contrast": lambda img, g: np.clip(60 + img * 0.2, 0, 255).astype(np.uint8),
}
# (OpenCV's default finds it, ours finds it, our largest distance from OpenCV's clean detection [px])
# on right01.jpg, as measured (OpenCV 5.1.0); glare-90 washes a dot out: nobody may find that grid
EXPECTED = {"glare-75": (False, True, 1.0), "glare-90": (False, False, None), "hand": (True, True, 0.1),
            "blur-1.5px": (True, True, 0.3), "dark-25%": (False, True, 0.2), "low-contrast": (False, True, 0.2)}


@pytest.mark.parametrize("case", list(DEGRADE))
def test_regression_degraded_real_photo(shared_data, case):
    """right01.jpg with glare painted on the card, a dark 'hand' over a corner, blur (sigma 1.5
    px), 25 % of the light, a fifth of the contrast: ours finds the grid wherever OpenCV's default
    does and more often, close to OpenCV's detection in the clean photo; a rejection says why."""
    img = cv2.imread(str(_photos(shared_data)[0]), cv2.IMREAD_GRAYSCALE)
    ok, clean = cv2.findCirclesGrid(img, (4, 11), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
    assert ok
    clean = clean.reshape(-1, 2)
    bad = DEGRADE[case](img, clean)
    cv_ok, _ = cv2.findCirclesGrid(bad, (4, 11), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
    pts, why, how = detect_pattern_info(bad, PHOTO_BOARD)
    want_cv, want_ours, tol = EXPECTED[case]
    assert bool(cv_ok) == want_cv
    assert (pts is not None) == want_ours, why
    if pts is None:
        assert "4 x 11" in why and ("inconsistent" in why or "not found" in why)
    else:
        assert how and np.max(np.linalg.norm(pts - clean, axis=1)) < tol


# ---------------------------------------------------------------------------- grid checks
def test_grid_consistency_flags_a_moved_dot():
    """The true dot centres of tests/data/calibration/circles_dark_corner.json (a distorted
    pinhole view) are consistent; one dot moved by 0.15 spacings is not, and only it."""
    d = json.loads((DATA / "circles_dark_corner.json").read_text())
    board = Board("circles", *d["pattern"], 0.03)
    truth = np.array(d["points_px"])
    dev, pred = grid_consistency(truth, board)
    assert np.max(dev) < 0.03
    step = np.linalg.norm(truth[1] - truth[0])
    moved = truth.copy()
    moved[17] += [0.15 * step, 0.0]
    dev2, _ = grid_consistency(moved, board)
    assert np.argmax(dev2) == 17 and dev2[17] > CONSISTENCY_TOL
    assert np.max(np.delete(dev2, 17)) < 0.1  # a neighbour's prediction moves by less


def test_mirrored_dot_grid_orders_are_put_right():
    """An asymmetric grid with an odd row count comes back either way up: the mirrored order
    (rows reversed) is turned back into the one a board seen from the front has."""
    board = Board("acircles", 4, 11, 0.02)
    front = 400 * board.object_points()[:, :2] + [100, 50]  # x right, y down: seen from the front
    mirrored = front.reshape(11, 4, 2)[::-1].reshape(-1, 2)
    np.testing.assert_array_equal(_right_handed(mirrored, board), front)
    np.testing.assert_array_equal(_right_handed(front, board), front)


def test_dot_area_limits_follow_the_grid():
    # 4 x 11 asymmetric on 640 x 512: longest side 10 spacings, a dot at most sqrt(2) spacings wide
    a0, a1, d_max = dot_area_limits_px((512, 640), Board("acircles", 4, 11, 0.02))
    assert d_max == pytest.approx(np.sqrt(2) * np.hypot(640, 512) / 10)
    assert a1 == pytest.approx(np.pi / 4 * d_max ** 2) and a0 == pytest.approx(np.pi * 1.5 ** 2)


def test_local_contrast_makes_dim_dots_black_on_white():
    """A dark dot on a card lit 10x more on one side: the stretched image has the dot near 0 on
    both sides and the card at 255."""
    yy, xx = np.mgrid[:100, :200]
    light = 20 + 180 * xx / 199.0
    img = light.copy()
    for cx in (30, 170):
        img[(xx - cx) ** 2 + (yy - 50) ** 2 <= 36] *= 0.3
    out = local_contrast(img.astype(np.uint8), 25, noise=1.0)
    assert out[50, 30] < 40 and out[50, 170] < 40 and out[50, 100] > 200

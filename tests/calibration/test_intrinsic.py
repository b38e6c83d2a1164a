"""Intrinsic calibration on rendered images with known truth, and bad inputs."""

import json
from pathlib import Path

import numpy as np
import pytest

from cabletrack.calibration.board import Board, View, detect_pattern, detect_views
from cabletrack.calibration.intrinsic import CalibrationError, calibrate_intrinsics
from cabletrack.calibration.intrinsic_model import intrinsic_covariance, parameters_from_camera, projection_std
from cabletrack.camera import CameraModel
from cabletrack.geometry import R_from_rvec, T_from_Rt, transform_points
from cabletrack.sim.calibration_images import RenderSettings, calibration_poses, render_calibration_set

BOARD = Board("chessboard", 9, 6, 0.03)
TRUTH = {
    "pinhole": CameraModel("t", "pinhole", 640, 480, [[520, 0, 322.3], [0, 518, 241.7], [0, 0, 1]],
                           [-0.28, 0.09, 0.0008, -0.0005, -0.012]),
    "pinhole8": CameraModel("t", "pinhole", 640, 480, [[520, 0, 318.8], [0, 519, 242.2], [0, 0, 1]],
                            [0.4, -0.05, 0.0006, -0.0004, 0.01, 0.7, -0.02, 0.03]),
    "fisheye": CameraModel("t", "fisheye", 640, 480, [[190, 0, 321.1], [0, 189.5, 238.6], [0, 0, 1]],
                           [0.02, -0.005, 0.001, 0.0002]),
    "omnidir": CameraModel("t", "omnidir", 640, 480, [[170, 0, 321.1], [0, 169.5, 238.6], [0, 0, 1]],
                           [-0.2, 0.01, 0.002]),
}
NOISE = 2.0
_cache = {}


def rendered(model, n=8, seed=3):
    key = (model, n, seed)
    if key not in _cache:
        views = render_calibration_set(TRUTH[model], BOARD, n, RenderSettings(noise_sigma=NOISE), seed=seed)
        det, rej, size = detect_views([(f"v{i}", v.image) for i, v in enumerate(views)], BOARD)
        _cache[key] = views, det, rej, size
    return _cache[key]


def _detection_rms(views, det):
    """RMS distance of detections from the rendered truth (board order or its 180-degree turn)."""
    errs = []
    truth = {f"v{i}": v.points_px for i, v in enumerate(views)}
    for d in det:
        t = truth[d.name]
        e = min((d.points_px - t, d.points_px[::-1] - t), key=lambda e: np.abs(e).max())
        errs.append(e)
    e = np.concatenate(errs)
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))


@pytest.mark.parametrize("model", ["pinhole", "pinhole8", "fisheye", "omnidir"])
def test_calibration_recovers_truth_within_3_sigma(model):
    views, det, rej, size = rendered(model)
    assert not rej and len(det) == 8
    res, info = calibrate_intrinsics(det, BOARD, model, size, cross_validate=False)
    # (result, info): the info's cost is half the sum of squared residuals of the result
    ssq = sum(float(np.sum(r ** 2)) for r in res.residuals.values())
    assert info.cost == pytest.approx(0.5 * ssq, rel=1e-9) and info.views_used == len(res.views_used) == 8
    assert info.time_s > 0 and info.stop
    truth = parameters_from_camera(model, TRUTH[model])
    z = (res.parameters - truth) / res.std
    if model == "pinhole8":
        # the rational model's numerator and denominator share a nearly free common factor over a
        # 60-degree field: k1..k6 are not identifiable one by one, the projection is
        z = z[[0, 1, 2, 3, 6, 7]]
        # rays of the observed points, through the truth: the estimate projects them within 3 of
        # its own predicted projection sigma
        pts = np.concatenate(list(res.observations.values()))
        rays, _ = TRUTH[model].unproject(pts)
        uv, _ = res.camera.project_camera(rays)
        sigma = projection_std(res.camera, model, res.covariance, rays)
        assert np.all(np.linalg.norm(uv - pts, axis=1) < 3 * sigma + 3 * res.rms_px)
    assert np.all(np.abs(z) < 3), dict(zip(res.parameter_names, np.round(z, 2)))
    # the residual RMS is the detection noise (from the rendered truth), less the fitted dof
    det_rms = _detection_rms(views, det)
    assert 0.8 * det_rms < res.rms_px < 1.05 * det_rms
    assert res.rms_px < 0.1
    assert len(res.views_used) == 8 and len(res.per_view_rms_px) == 8


def test_our_covariance_matches_opencv_std_devs():
    _, det, _, size = rendered("pinhole")
    res, _ = calibrate_intrinsics(det, BOARD, "pinhole", size, cross_validate=False)
    obs = np.array([res.observations[n] for n in res.views_used])
    poses = np.array([res.poses[n] for n in res.views_used])
    cov, s2 = intrinsic_covariance(res.camera, "pinhole", BOARD, obs, poses)
    assert np.allclose(np.sqrt(np.diag(cov)), res.std, rtol=0.03)
    n = obs.shape[0] * obs.shape[1]
    assert s2 == pytest.approx(res.rms_px ** 2 * n / (2 * n - 9 - 6 * obs.shape[0]), rel=1e-6)


def test_cross_validation():
    _, det, _, size = rendered("fisheye")
    res, _ = calibrate_intrinsics(det, BOARD, "fisheye", size, cross_validate=True)
    cv = res.cross_validation
    assert cv["done"] and set(cv["halves"][0]).isdisjoint(cv["halves"][1])
    # two halves of clean data agree to a fraction of a pixel where corners were seen
    assert cv["rms_px_covered_rotation_fitted"] <= cv["rms_px_covered"] + 1e-12
    assert cv["max_px_covered_rotation_fitted"] < 0.5


def test_image_without_pattern_is_skipped_and_too_few_views_is_an_error(tmp_path):
    _, det, _, size = rendered("pinhole")
    views = render_calibration_set(TRUTH["pinhole"], BOARD, 2, seed=9)
    blank = np.full((480, 640), 128, np.uint8)
    bad_file = tmp_path / "junk.png"
    bad_file.write_bytes(b"not a png")
    found, rejected, size2 = detect_views([("a", views[0].image), ("blank", blank), ("junk", bad_file),
                                           ("small", blank[:100, :100]), ("b", views[1].image)], BOARD)
    assert [v.name for v in found] == ["a", "b"] and size2 == (640, 480)
    reasons = {r["view"]: r["reason"] for r in rejected}
    assert "not found" in reasons["blank"] and "read" in reasons["junk"] and "differs" in reasons["small"]
    with pytest.raises(CalibrationError, match="too few good views: 2 .*3 rejected.*at least 3"):
        calibrate_intrinsics(found, BOARD, "pinhole", size2, rejected=rejected)


def test_wrong_pattern_size_is_not_found():
    views, _, _, _ = rendered("pinhole")
    pts, why = detect_pattern(views[0].image, Board("chessboard", 10, 6, 0.03))
    assert pts is None and "10 x 6" in why
    with pytest.raises(ValueError, match="expected 54 x 2 points"):
        calibrate_intrinsics([View("x", np.zeros((40, 2)))] * 4, BOARD, "pinhole", (640, 480))
    with pytest.raises(ValueError, match="unknown calibration model"):
        calibrate_intrinsics([], BOARD, "kb", (640, 480))


def test_views_that_break_the_fisheye_solver_are_named_and_dropped():
    _, det, _, size = rendered("fisheye")
    truth = parameters_from_camera("fisheye", TRUTH["fisheye"])
    rng = np.random.default_rng(0)
    # the board seen edge-on: its corners on a line (OpenCV's solver returns an RMS of ~1000 px)
    T = T_from_Rt(R_from_rvec([np.pi / 2, 0, 0]), [-0.12, 0.0, 0.5])
    flat, _ = TRUTH["fisheye"].project_camera(transform_points(T, BOARD.object_points()))
    # a view whose points are scrambled: no board pose explains it
    scrambled = det[0].points_px[rng.permutation(BOARD.n_points)]
    res, _ = calibrate_intrinsics(list(det) + [View("flat", flat), View("scrambled", scrambled)], BOARD, "fisheye",
                               size, cross_validate=False)
    reasons = {r["view"]: r["reason"] for r in res.views_rejected}
    assert set(reasons) == {"flat", "scrambled"} and "edge-on" in reasons["flat"]
    assert len(res.views_used) == 8
    assert np.all(np.abs(res.parameters - truth) < 3 * res.std)


@pytest.mark.parametrize("board", [Board("circles", 7, 5, 0.03), Board("acircles", 4, 9, 0.02)], ids=["circles", "acircles"])
def test_dot_grids_detected_and_calibrated(board):
    views = render_calibration_set(TRUTH["pinhole"], board, 8, RenderSettings(noise_sigma=NOISE), seed=3)
    det, rej, size = detect_views([(f"v{i}", v.image) for i, v in enumerate(views)], board)
    assert not rej and len(det) == 8
    # every dot in the board's order (or its 180-degree turn for the symmetric grid): centres
    # within 0.1 px of the projected dot centres (the rest is the perspective bias of circles)
    assert _detection_rms(views, det) < 0.06
    res, _ = calibrate_intrinsics(det, board, "pinhole", size, cross_validate=False)
    z = (res.parameters - parameters_from_camera("pinhole", TRUTH["pinhole"])) / res.std
    assert np.all(np.abs(z) < 3), dict(zip(res.parameter_names, np.round(z, 2)))
    assert res.rms_px < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("model", ["fisheye", "omnidir"])
def test_reported_std_matches_monte_carlo(model):
    """Our covariance (used for fisheye and omnidir) against the scatter of repeated calibrations
    of the same views with fresh Gaussian detection noise (seeded)."""
    cam = TRUTH[model]
    poses = calibration_poses(cam, BOARD, 8, seed=5)
    clean = np.array([cam.project_camera(transform_points(T, BOARD.object_points()))[0] for T in poses])
    sigma = 0.1
    rng = np.random.default_rng(123)
    rays, _ = cam.unproject(np.array([[320.0, 240.0], [150.0, 120.0], [500.0, 380.0]]))
    est, stds, uvs, uv_std = [], [], [], []
    for _ in range(25):
        noisy = clean + rng.normal(0.0, sigma, clean.shape)
        res, _ = calibrate_intrinsics([View(f"v{i}", p) for i, p in enumerate(noisy)], BOARD, model, (640, 480),
                                   cross_validate=False, reject_outlier_views=False)
        est.append(res.parameters)
        stds.append(res.std)
        uvs.append(res.camera.project_camera(rays)[0])
        uv_std.append(projection_std(res.camera, model, res.covariance, rays))
    mc = np.std(est, axis=0, ddof=1)
    predicted = np.mean(stds, axis=0)
    # 25 trials: the sample std is within about +-28 % of the true one at 95 %
    assert np.all(np.abs(mc / predicted - 1) < 0.4), dict(zip(res.parameter_names, np.round(mc / predicted, 2)))
    # and the projection of fixed rays: scatter radius sqrt(var x + var y) against projection_std
    uvs = np.array(uvs)
    mc_uv = np.sqrt(np.var(uvs[..., 0], axis=0, ddof=1) + np.var(uvs[..., 1], axis=0, ddof=1))
    assert np.all(np.abs(mc_uv / np.mean(uv_std, axis=0) - 1) < 0.4), mc_uv / np.mean(uv_std, axis=0)


DATA = Path(__file__).resolve().parents[1] / "data" / "calibration"


def test_regression_fisheye_solver_throws_from_its_own_start():
    """tests/data/calibration/fisheye_init_failure.json: 4 good views on which cv2.fisheye.calibrate
    (5.1.0) throws from its default start; the restart from another focal length calibrates them."""
    d = json.loads((DATA / "fisheye_init_failure.json").read_text())
    views = [View(n, np.array(p)) for n, p in d["views"].items()]
    res, _ = calibrate_intrinsics(views, BOARD, "fisheye", tuple(d["image_size"]), cross_validate=False)
    assert not res.views_rejected and len(res.views_used) == 4
    truth = np.r_[np.array(d["truth"]["K"])[[0, 1, 0, 1], [0, 1, 2, 2]], d["truth"]["dist"]]
    assert np.all(np.abs(res.parameters - truth) < 3 * res.std)


@pytest.mark.slow
def test_omnidir_calibrates_views_beyond_90_degrees():
    """A 160-degree-field Scaramuzza camera; one view reaches 95 degrees off axis, where OpenCV's
    fisheye initialisation cannot go: that view joins the bundle from PnP on the rays."""
    cam = CameraModel("w", "omnidir", 640, 480, [[150, 0, 321.1], [0, 149.5, 238.6], [0, 0, 1]], [-0.25, 0.0, 0.0])
    views = render_calibration_set(cam, BOARD, 10, RenderSettings(noise_sigma=NOISE), seed=2)
    widest = max(np.degrees(np.arccos(cam.unproject(v.points_px)[0][:, 2]).max()) for v in views)
    assert widest > 90
    det, rej, size = detect_views([(f"v{i}", v.image) for i, v in enumerate(views)], BOARD)
    res, _ = calibrate_intrinsics(det, BOARD, "omnidir", size, cross_validate=False)
    assert not rej and not res.views_rejected and len(res.views_used) == 10
    z = (res.parameters - parameters_from_camera("omnidir", cam)) / res.std
    assert np.all(np.abs(z) < 3), dict(zip(res.parameter_names, np.round(z, 2)))

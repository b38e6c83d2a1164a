"""Rendered calibration images against analytic truth."""

import numpy as np
import pytest

from cabletrack.calibration.board import Board
from cabletrack.camera import CameraModel
from cabletrack.geometry import T_from_Rt, transform_points
from cabletrack.sim.calibration_images import (RenderSettings, board_reflectance, calibration_poses, render_view)

CLEAN = RenderSettings(blur_sigma_px=0.0, noise_sigma=0.0, vignetting=0.0, gradient=0.0)
PIN = CameraModel("p", "pinhole", 640, 480, [[100.0, 0, 319.5], [0, 100.0, 239.5], [0, 0, 1]], [])


def test_reflectance_of_the_chessboard_squares_and_border():
    b = Board("chessboard", 5, 4, 0.1)
    s = 0.1
    xy = np.array([[0.5 * s, 0.5 * s], [-0.5 * s, -0.5 * s], [0.5 * s, -0.5 * s], [1.5 * s, 0.5 * s],
                   [-1.5 * s, 0.5 * s], [10.0, 10.0]])
    r = board_reflectance(b, xy)
    assert r[:5].tolist() == [0.0, 0.0, 1.0, 1.0, 1.0] and np.isnan(r[5])


def test_anti_aliasing_is_the_box_filter_of_an_axis_aligned_edge():
    b = Board("chessboard", 5, 4, 0.1)
    w = 0.004  # pixel footprint [m]
    du, dv = np.array([[w, 0.0]]), np.array([[0.0, w]])
    # a pixel centred a quarter footprint into the dark square (0, 0): 3/4 dark, 1/4 white
    for x, expect in ((0.0, 0.5), (w / 4, 0.25), (-w / 4, 0.75), (w, 0.0)):
        assert board_reflectance(b, np.array([[x, 0.05]]), du, dv)[0] == pytest.approx(expect, abs=1e-12)


def test_fronto_parallel_board_renders_exact_squares():
    # f = 100 px, board at 1 m, 0.1 m squares = 10 px, corner (0, 0) on a pixel boundary (u = 319.5)
    b = Board("chessboard", 5, 4, 0.1)
    T = T_from_Rt(np.eye(3), [0.0, 0.0, 1.0])
    v = render_view(PIN, b, T, CLEAN)
    img = v.image.astype(int)
    # the pixel centred 5 px right and below the first corner lies in square (0, 0): dark
    assert img[239 + 5, 319 + 5] == 30 and img[239 + 5, 319 + 15] == 220 and img[239 - 5, 319 + 5] == 220
    patch = img[240 - 10:240 + 30, 320 - 10:320 + 40]  # the checkered area: every pixel is in one square
    assert set(np.unique(patch)) == {30, 220}
    assert np.allclose(v.points_px[0], [319.5, 239.5], atol=1e-12) and v.valid.all()


def test_dot_centroid_is_the_projected_centre_when_fronto_parallel():
    b = Board("circles", 4, 3, 0.1, dot_radius_m=0.03)
    T = T_from_Rt(np.eye(3), [-0.137, -0.072, 1.0])
    v = render_view(PIN, b, T, CLEAN)
    dark = (220.0 - v.image.astype(float)) / 190.0
    yy, xx = np.mgrid[0:480, 0:640]
    for c in v.points_px:
        m = (np.hypot(xx - c[0], yy - c[1]) < 4.5)
        wgt = dark * m
        cen = np.array([(wgt * xx).sum(), (wgt * yy).sum()]) / wgt.sum()
        assert np.linalg.norm(cen - c) < 0.01
        # the dot's area, 3 px radius: pi r^2 of darkness, plus pi w^2 / 3 from the linear ramp across
        # the curved edge (w, the half footprint along the normal, 0.5 to 0.71 px): +1.2 to +1.9 %
        assert np.pi * (9 + 0.25 / 3) < wgt.sum() < np.pi * (9 + 0.5 / 3) + 0.05


@pytest.mark.parametrize("model,dist", [("fisheye", [0.02, -0.005, 0.001, 0.0002]), ("omnidir", [-0.2, 0.01, 0.002])])
def test_poses_keep_the_board_inside_the_image(model, dist):
    cam = CameraModel("c", model, 640, 480, [[170, 0, 321.1], [0, 169.5, 238.6], [0, 0, 1]], dist)
    b = Board("chessboard", 9, 6, 0.03)
    poses = calibration_poses(cam, b, 9, seed=4)
    for T in poses:
        uv, ok = cam.project_camera(transform_points(T, b.object_points()))
        assert ok.all() and cam.in_image(uv, 10.0).all()
    # stratified: the board centres fall in every third of the image
    centres = np.array([cam.project_camera(transform_points(T, b.object_points()).mean(axis=0))[0] for T in poses])
    assert len(set((centres[:, 0] // (640 / 3)).astype(int))) == 3


def test_noise_has_the_rendered_standard_deviation():
    st = RenderSettings(blur_sigma_px=0.0, noise_sigma=3.0, vignetting=0.0, gradient=0.0)
    b = Board("chessboard", 5, 4, 0.1)
    T = T_from_Rt(np.eye(3), [0.0, 0.0, 1.0])
    a = render_view(PIN, b, T, st, seed=1).image.astype(float)
    c = render_view(PIN, b, T, st, seed=2).image.astype(float)
    d = (a - c)[:100, :200]  # background only
    assert d.std() == pytest.approx(np.sqrt(2 * (9.0 + 1 / 12)), rel=0.05)


def test_written_set_reads_back(tmp_path):
    import json

    import cv2

    from cabletrack.sim.calibration_images import write_calibration_set

    b = Board("chessboard", 5, 4, 0.1)
    paths = write_calibration_set(tmp_path, PIN, b, 2, CLEAN, seed=7)
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert [p.name for p in paths] == sorted(truth["views"]) and truth["board"]["cols"] == 5
    img = cv2.imread(str(paths[1]), cv2.IMREAD_GRAYSCALE)
    T = np.array(truth["views"][paths[1].name]["T_C_B"])
    again = render_view(PIN, b, T, CLEAN, seed=7 * 1000 + 1)
    assert np.array_equal(img, again.image)
    assert np.allclose(truth["views"][paths[1].name]["points_px"], again.points_px)

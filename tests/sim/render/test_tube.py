"""The glowing tube in the renderer: ray hits against the cylinder's geometry, the covered area
against the projected silhouette, occluders."""

import numpy as np
import pytest

from cabletrack.camera import CameraModel
from cabletrack.geometry.transforms import T_from_Rt
from cabletrack.sim.render.tube import Tube, draw_tube, ray_tube_hits, render_tube_view

TUBE = Tube.make([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.2667, 0.0533)


def _looking_down(distance_m, f_px=800.0, size=(640, 480)):
    """A pinhole camera at (0, 0, distance) looking down -z (x right in the image)."""
    R = np.diag([1.0, -1.0, -1.0])
    K = np.array([[f_px, 0, (size[0] - 1) / 2], [0, f_px, (size[1] - 1) / 2], [0, 0, 1]])
    return CameraModel("down", "pinhole", size[0], size[1], K, [], T_from_Rt(R, -R @ [0, 0, distance_m]))


def test_ray_hits_side_cap_and_miss():
    o = np.array([0.0, 0.0, 2.0])
    d = np.array([[0.0, 0.0, -1.0],  # onto the side, through the axis
                  [0.0, 0.0, 1.0],  # away
                  [0.0, 0.1, -1.0]])  # past the side (0.2 m off at z = 0)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    t = ray_tube_hits(o, d, TUBE)
    assert t[0] == pytest.approx(2.0 - 0.0533 / 2, abs=1e-12)
    assert np.isinf(t[1]) and np.isinf(t[2])
    # along the axis onto the end cap
    t = ray_tube_hits(np.array([1.0, 0.01, 0.0]), np.array([[-1.0, 0.0, 0.0]]), TUBE)
    assert t[0] == pytest.approx(1.0 - 0.2667 / 2, abs=1e-12)


def test_covered_area_is_the_silhouette():
    """Seen from straight above at 2 m, the silhouette is a rectangle L x D scaled by f / range
    (the side's tangent lines at range sqrt(d^2 - r^2), widening by d / sqrt(d^2 - r^2))."""
    d, r, f = 2.0, 0.0533 / 2, 800.0
    cam = _looking_down(d, f)
    img = np.zeros((cam.height, cam.width), np.float32)
    tr = draw_tube(img, cam, TUBE, 1.0, supersample=4)
    width_px = 2 * f * np.tan(np.arcsin(r / d))
    length_px = f * 0.2667 / (d - r)  # the nearest generatrix bounds the ends
    assert tr["covered_px"] == pytest.approx(width_px * length_px, rel=0.01)
    assert img.sum() == pytest.approx(tr["covered_px"], rel=1e-5)


def test_occluder_hides_part_of_the_tube():
    cam = _looking_down(2.0)
    img = np.zeros((cam.height, cam.width), np.float32)
    full = draw_tube(img, cam, TUBE, 1.0)["covered_px"]
    img[:] = 0
    tr = draw_tube(img, cam, TUBE, 1.0, occluders=[(np.array([0.04, 0.0, 1.0]), 0.02)])
    assert tr["hidden_px"] > 0.2 * full  # a 16 px disk across a 21 px wide tube
    assert tr["covered_px"] + tr["hidden_px"] == pytest.approx(full, rel=1e-6)


def test_render_view_plateau_and_ends():
    cam = _looking_down(2.0)
    img, tr = render_tube_view(cam, TUBE, noise=False)
    x0, y0, x1, y1 = tr["bbox"]
    cx, cy = np.round(cam.project(TUBE.centre_m)[0]).astype(int)
    # a covered pixel reads 60 % of saturation above the background
    from cabletrack.sim.render.models import SensorModel
    s = SensorModel(hot_pixels=0)
    assert img[cy, cx] == pytest.approx(s.black_level_dn + (0.6 * s.saturation_e + 20) / s.electrons_per_dn, abs=1)
    np.testing.assert_allclose(tr["ends_uv"], cam.project(TUBE.ends_m)[0], atol=1e-9)
    assert x0 <= tr["ends_uv"][:, 0].min() and tr["ends_uv"][:, 0].max() <= x1

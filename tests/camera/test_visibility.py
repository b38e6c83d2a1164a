"""Tests of cabletrack.camera.visibility: the emitter's cone and its body, against analytic geometry."""

import numpy as np

from cabletrack.camera.visibility import emitter_visibility


def test_cone_boundary_is_the_half_angle():
    """An emitter at the origin pointing +x, cameras 10 m away at known angles from its axis."""
    ang = np.radians([0.0, 30.0, 59.9, 60.1, 89.0, 91.0, 180.0])
    cams = 10 * np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
    v = emitter_visibility(cams, [0.0, 0, 0], [1.0, 0, 0], np.cos(np.radians(60.0)))
    np.testing.assert_array_equal(v.facing, [True, True, True, False, False, False, False])
    # the half space in front of the package (cos_min = 0): everything up to 90 degrees
    h = emitter_visibility(cams, [0.0, 0, 0], [1.0, 0, 0], 0.0)
    np.testing.assert_array_equal(h.facing, [True, True, True, True, True, False, False])
    assert not v.occluded.any()


def test_the_body_hides_what_lies_behind_it():
    """An emitter on the surface of a cylinder of radius 0.4 m, half length 2 m, pointing out (+x):
    a camera beyond the far side sees it only through the body; one on the near side sees it."""
    p, d = [0.4, 0.0, 0.0], [1.0, 0.0, 0.0]
    far, near = [-10.0, 0.0, 0.0], [10.0, 1.0, 0.0]
    v = emitter_visibility(np.array([far, near]), p, d, -1.0, body_radius_m=0.4, body_half_length_m=2.0)
    np.testing.assert_array_equal(v.occluded, [True, False])
    np.testing.assert_array_equal(v.visible, [False, True])
    # an emitter beyond the top cap, seen from below through the body, and from beside it
    q = [0.0, 0.0, 2.2]
    v2 = emitter_visibility(np.array([[0.0, 0.0, -10.0], [5.0, 0.0, 2.2]]), q, [0.0, 0.0, 0.0], -1.0,
                            body_radius_m=0.4, body_half_length_m=2.0)
    np.testing.assert_array_equal(v2.visible, [False, True])
    # no body: nothing is occluded
    assert not emitter_visibility(np.array([far]), p, d, -1.0).occluded.any()


def test_broadcasting_cameras_by_emitters():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(3, 1, 3)) * 10
    p = rng.normal(size=(1, 5, 3)) * 0.1
    d = rng.normal(size=(1, 5, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    v = emitter_visibility(c, p, d, np.full((1, 5), 0.5), body_radius_m=0.05, body_half_length_m=0.1)
    assert v.facing.shape == v.occluded.shape == (3, 5)
    # each entry as its own call
    for i in range(3):
        for j in range(5):
            w = emitter_visibility(c[i, 0], p[0, j], d[0, j], 0.5, body_radius_m=0.05, body_half_length_m=0.1)
            assert w.visible == v.visible[i, j]

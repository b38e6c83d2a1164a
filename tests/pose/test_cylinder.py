"""The 5-DOF tube pose from every camera at once: exact on exact rays, its covariance against Monte
Carlo, the ends' gauge, bad input (one camera, an outlier end). Rendered images: tests/sim/test_lab.py."""

import numpy as np
import pytest

from cabletrack.camera import cameras_from_plant
from cabletrack.pose.cylinder import solve_cylinder
from cabletrack.vision.tube import TubeImage

L, D = 0.2667, 0.0533
CENTRE = np.array([0.1, 0.15, 0.45])
AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def _corner(C, c, a, side):
    """The extreme corner ray (W) of the section through C, toward end ``side`` (geometry alone)."""
    v = c - C
    w = v - (v @ a) * a
    w /= np.linalg.norm(w)
    P = c + side * 0.5 * L * a
    best = None
    for q in (P + 0.5 * D * w, P - 0.5 * D * w):
        u = (q - C) / np.linalg.norm(q - C)
        s = side * (u @ a)
        if best is None or s > best[0]:
            best = (s, u)
    return best[1]


def _tubes(cams, rng=None, sigma=2e-4, sigma_end=5e-4, ends=True, centre=CENTRE, axis=AXIS):
    """Ideal tube images: rays to 12 axis points (in the plane through the camera and the axis,
    moved off it by N(0, sigma) [rad]) and to the two extreme corners (N(0, sigma_end) along)."""
    out = []
    for cam in cams:
        R, C = cam.T_C_W[:3, :3], cam.centre_W
        pts = centre + np.outer(np.linspace(-0.4, 0.4, 12) * L, axis)
        d = (pts - C) / np.linalg.norm(pts - C, axis=1, keepdims=True)
        m = np.cross(centre - C, axis)
        m /= np.linalg.norm(m)
        if rng is not None:
            d = d + rng.normal(0, sigma, (len(d), 1)) * m
            d /= np.linalg.norm(d, axis=1, keepdims=True)
        e = np.array([_corner(C, centre, axis, -1), _corner(C, centre, axis, 1)])
        if rng is not None:
            along = np.cross(m, e)
            e = e + rng.normal(0, sigma_end, (2, 1)) * along
            e /= np.linalg.norm(e, axis=1, keepdims=True)
        t = TubeImage(cam.name, True, "", d @ R.T, np.zeros((12, 2)), np.full(12, sigma), m)
        if ends:
            t.end_rays_C = e @ R.T
            t.end_seen = np.ones(2, bool)
            t.end_reason = np.array(["", ""], dtype=object)
            t.sigma_end_rad = np.full(2, sigma_end)
        out.append(t)
    return out


@pytest.fixture(scope="module")
def cams(lab):
    return cameras_from_plant(lab)


def test_exact_rays_give_the_truth(cams):
    r = solve_cylinder(cams, _tubes(cams), length_m=L, diameter_m=D)
    assert r.valid and r.along_observable and r.ends_used == 8
    e = r.errors(CENTRE, AXIS)
    assert e["axis_rad"] < 1e-9 and e["centre_m"] < 1e-9
    assert r.rejected == []


def test_covariance_against_monte_carlo(cams):
    """NEES over 100 noisy trials: mean 5 (chi2, 5 dof) within 3 of its standard errors (0.32); seed 7."""
    rng = np.random.default_rng(7)
    nees = [solve_cylinder(cams, _tubes(cams, rng), length_m=L, diameter_m=D, gate=10).errors(CENTRE, AXIS)["nees"]
            for _ in range(100)]
    assert 4.0 < np.mean(nees) < 6.0, np.mean(nees)


def test_without_ends_the_position_along_is_free(cams):
    r = solve_cylinder(cams, _tubes(cams, ends=False), length_m=L, diameter_m=D)
    assert r.valid and not r.along_observable and r.ends_used == 0
    e = r.errors(CENTRE, AXIS)
    assert e["axis_rad"] < 1e-9 and e["centre_perp_m"] < 1e-9
    # the covariance has no variance along the axis (the gauge)
    assert abs(r.axis @ r.cov[2:, 2:] @ r.axis) < 1e-20


def test_an_outlier_end_is_dropped(cams):
    tubes = _tubes(cams)
    d = tubes[1].end_rays_C[1] + [0.02, 0.0, 0.0]  # 20 mrad off: an occluder's cut taken for the end
    tubes[1].end_rays_C[1] = d / np.linalg.norm(d)
    r = solve_cylinder(cams, tubes, length_m=L, diameter_m=D)
    e = r.errors(CENTRE, AXIS)
    assert r.ends_used == 7 and e["centre_m"] < 1e-9
    assert [x["camera"] for x in r.rejected] == [cams[1].name]


def test_one_camera_is_not_enough(cams):
    tubes = _tubes(cams)
    for t in tubes[1:]:
        t.seen, t.reason = False, "no bright region"
    r = solve_cylinder(cams, tubes, length_m=L, diameter_m=D)
    assert not r.valid
    assert "seen by 1 camera ['ne']" in r.reason and "nw: no bright region" in r.reason


def test_unknown_camera_raises(cams):
    tubes = _tubes(cams[:2])
    tubes[0].camera = "zz"
    with pytest.raises(ValueError, match="'zz'"):
        solve_cylinder(cams, tubes, length_m=L, diameter_m=D)

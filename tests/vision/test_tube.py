"""The tube's centre line and ends in a fisheye frame, against the truth of the rendered tube:
the centre-line rays in the plane through the camera centre and the axis, the ends on the
section's extreme corners."""

import numpy as np
import pytest

from cabletrack.camera import cameras_from_plant
from cabletrack.sim.lab import tripod_settings
from cabletrack.sim.render.tube import Tube, render_tube_view
from cabletrack.vision.tube import detect_tube


@pytest.fixture(scope="module")
def scene(lab):
    cams = cameras_from_plant(lab)
    s = tripod_settings(lab, step="120min")[2]
    tube = Tube.make(s.centre_m, s.axis, lab.receiver.length_m, lab.receiver.diameter_m)
    return cams, tube


def _true_corner_rays(cam, tube):
    """(2, 3) in C: per end (-a, +a), the corner of the section through the camera centre that lies
    furthest along the axis as the camera sees it (computed here from the geometry alone)."""
    Cw = cam.centre_W
    a, c, r = tube.axis, tube.centre_m, tube.diameter_m / 2
    v = c - Cw
    w = v - (v @ a) * a
    w /= np.linalg.norm(w)
    out = []
    for side, P in zip((-1, 1), tube.ends_m):
        best = None
        for q in (P + r * w, P - r * w):
            u = (q - Cw) / np.linalg.norm(q - Cw)
            along = side * (u @ a - (v / np.linalg.norm(v)) @ a)  # further along a (or -a)
            if best is None or along > best[0]:
                best = (along, u)
        out.append(cam.T_C_W[:3, :3] @ best[1])
    return np.array(out)


def test_centre_line_in_the_axis_plane_and_ends_on_the_corners(scene):
    cams, tube = scene
    for k, cam in enumerate(cams):
        img, _ = render_tube_view(cam, tube, noise=False)
        t = detect_tube(img, cam)
        assert t.seen, t.reason
        pix = t.info["pixel_rad"]
        m = np.cross(tube.centre_m - cam.centre_W, tube.axis)
        m = cam.T_C_W[:3, :3] @ (m / np.linalg.norm(m))
        off = t.centre_rays_C @ m / pix
        assert np.max(np.abs(off)) < 0.06, (cam.name, off)  # [px]
        assert len(t.centre_rays_C) >= 5
        truth = _true_corner_rays(cam, tube)
        assert t.end_seen.all()
        for j in range(2):  # the end rays are in slice order: match them to the nearer true corner
            ang = min(np.arccos(np.clip(t.end_rays_C[j] @ truth[i], -1, 1)) for i in range(2)) / pix
            assert ang < 0.3, (cam.name, j, ang)  # [px]


def test_noise_sigma_covers_the_line_offset(scene):
    """With noise, each camera's centre line sits off the true plane by no more than 3 of the sigma
    that its slices' sigmas give the line's offset (sigma / sqrt(k)); the slices scatter less than
    their sigma (it carries the systematic part that does not average)."""
    cams, tube = scene
    for k, cam in enumerate(cams):
        img, _ = render_tube_view(cam, tube, seed=40 + k)
        t = detect_tube(img, cam)
        m = np.cross(tube.centre_m - cam.centre_W, tube.axis)
        m = cam.T_C_W[:3, :3] @ (m / np.linalg.norm(m))
        off = t.centre_rays_C @ m
        n = len(off)
        assert abs(off.mean()) < 3 * t.sigma_rad[0] / np.sqrt(n), cam.name
        assert np.sqrt(np.mean(off ** 2)) < 1.5 * t.sigma_rad[0], cam.name


def test_no_tube_and_wrong_frame(scene):
    cams, _ = scene
    dark = np.full((cams[0].height, cams[0].width), 4, np.uint8)
    t = detect_tube(dark, cams[0])
    assert not t.seen and "no bright region" in t.reason
    with pytest.raises(ValueError, match="must be 1024 x 1280"):
        detect_tube(np.zeros((10, 10)), cams[0])

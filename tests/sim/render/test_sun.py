"""Tests of cabletrack.sim.render.sun: the sun in view is a saturated disk of its angular size."""

from __future__ import annotations

import numpy as np
import pytest

from cabletrack.sim.render import receiver_pose, render_view, sun_vector_at


def test_sun_in_view_is_a_saturated_disk_with_the_right_size(mosaic):
    s = sun_vector_at(mosaic, "2026-12-21T11:00:00Z")  # low SSE sun in n-low, no cable across it
    T, note = receiver_pose(mosaic, s)
    assert note == ""
    r = render_view(mosaic, "n-low", T, s, seed=3)
    assert r.sun_uv is not None
    u, v = np.round(r.sun_uv).astype(int)
    cam = r.camera
    f = cam.K[0, 0]
    assert r.sun_radius_px == pytest.approx(4.65e-3 * f, rel=1e-9)
    disk = r.image[v - 4:v + 5, u - 4:u + 5]
    assert np.all(disk == 255)
    # The column through the sun carries smear well above the background far from the sun.
    far_col = r.image[:, u + 300] if u + 300 < cam.width else r.image[:, u - 300]
    col = r.image[:, u]
    assert np.median(col) > np.median(far_col) + 2

"""Tests of cabletrack.pose.layout and cabletrack.pose.visibility: ray-cylinder occlusion, LED visibility."""

import numpy as np

from cabletrack.pose import visible_leds
from cabletrack.camera import camera_set
from cabletrack.geometry.transforms import T_from_Rt


def test_visibility_cone_and_body(cams, layout):
    """Receiver vertical at (0, 3, 8): the low camera on the east mast sees the LEDs pointing its way only."""
    T = T_from_Rt(np.eye(3), [0.0, 3.0, 8.0])
    uv, vis = visible_leds(cams, layout, T)
    centres = camera_set(cams).centres_W
    c = int(np.argmin(np.linalg.norm(centres - [21.0, 0.0, 8.0], axis=1)))
    to_cam = centres[c] - [0.0, 3.0, 8.0]
    assert abs(to_cam[2]) < 1e-9  # a camera at the receiver's height
    to_cam_led = centres[c] - (layout.positions_m + [0.0, 3.0, 8.0])  # from each LED (R = W here)
    ang = np.degrees(np.arccos(np.sum(layout.directions * to_cam_led, axis=1) / np.linalg.norm(to_cam_led, axis=1)))
    np.testing.assert_array_equal(vis[c], ang < 60.0 - 1e-9)
    # without the emission cones (half angle 180 deg), the body still hides the far side of the
    # lower ring from the camera 8 m above the receiver's centre on the same mast (the lines of
    # sight cross the body)
    from cabletrack.pose import LedLayout
    lay = LedLayout(layout.positions_m, layout.directions, np.full(len(layout.ids), np.pi), layout.ids,
                    layout.body_radius_m, layout.body_half_length_m)
    _, vis2 = visible_leds(cams, lay, T)
    h = int(np.argmin(np.linalg.norm(centres - (centres[c] + [0.0, 0.0, 8.0]), axis=1)))
    far_lower = (layout.positions_m[:, 2] < 0) & (layout.directions @ to_cam < -0.8 * np.linalg.norm(to_cam))
    assert far_lower.sum() >= 2
    assert not vis2[h][far_lower].any() and vis2[h][~far_lower & (layout.positions_m[:, 2] > 0)].all()


def test_layout_ids_are_strings_and_rows_are_found():
    from cabletrack.pose import LedLayout
    import pytest

    P = np.zeros((3, 3))
    lay = LedLayout(P, P, np.ones(3), [0, 7, 12])  # integer ids read as their decimal strings
    assert lay.ids.tolist() == ["0", "7", "12"]
    np.testing.assert_array_equal(lay.row_of(["12", "", "0", "3", "7"]), [2, -1, 0, -2, 1])
    assert LedLayout(P, P, np.ones(3), ["T01", "led7", " 007 "]).ids.tolist() == ["T01", "led7", "7"]
    with pytest.raises(ValueError, match="unique"):
        LedLayout(P, P, np.ones(3), ["7", 7, "a"])

"""Tests of cabletrack.sim.render.leds: occlusion by the receiver's own body."""

from __future__ import annotations

import numpy as np

from cabletrack.camera import camera_from_plant
from cabletrack.geometry import T_from_Rt, rotation_between
from cabletrack.sim.render import led_visibility

def _pose(center, axis=(0.0, 0.0, 1.0)):
    R = rotation_between(np.array([0.0, 0.0, 1.0]), np.asarray(axis, float))
    return T_from_Rt(R, np.asarray(center, float))


def test_receiver_body_hides_an_led_behind_it(mosaic):
    """With the radial LED rings (radius 0.55 m > body radius 0.4 m) the body never hides an LED that
    faces the camera, so a test LED is added at the mirror end, 0.2 m off the axis and pointing along
    +z, and the camera looks down the axis from beyond the sun end: the body lies on its line of sight.
    Turned side-on, the same LED is seen."""
    from cabletrack.plant import plant_from_dict

    data = mosaic.model_dump()
    data["receiver"]["leds"][8].update(position_m=(0.0, 0.2, -2.1), direction=(0.0, 0.0, 1.0))
    plant = plant_from_dict(data)
    cam = camera_from_plant(plant.camera("e-low"))
    K = -cam.T_C_W[:3, :3].T @ cam.T_C_W[:3, 3]
    c = np.array([0.0, 3.0, 8.0])
    to_cam = (K - c) / np.linalg.norm(K - c)
    v = led_visibility(plant, cam, _pose(c, to_cam))
    assert v["hidden_by"][8] == "receiver"
    assert np.cos(v["emission_angle_rad"][8]) > 0.99
    side = np.cross(to_cam, [0.0, 0.0, 1.0])
    v2 = led_visibility(plant, cam, _pose(c, side / np.linalg.norm(side)))
    assert v2["hidden_by"][8] != "receiver"
    assert not np.any(v2["hidden_by"] == "receiver")

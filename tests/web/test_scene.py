"""The page's plant: each camera's drawn field of view projects back onto its image corners, the
cables' shapes end where the cable robot model says, and the recorded rows read back the database."""

from __future__ import annotations

import datetime as _dt

import numpy as np

from cabletrack.camera import cameras_from_plant
from cabletrack.control.safety import stow_pose
from cabletrack.plant import load_plant
from cabletrack.web.scene import CableShapes, axis_tolerance_rad, scene_dict


def test_fields_of_view_project_onto_the_image_corners():
    plant = load_plant("mosaic-30m")
    s = scene_dict(plant)
    for cam, c in zip(cameras_from_plant(plant), s["cameras"]):
        uv = cam.project(np.array(c["fov_m"]))
        uv = uv[0] if isinstance(uv, tuple) else uv
        w, h = cam.width - 1.0, cam.height - 1.0
        assert np.allclose(uv, [[0, 0], [w, 0], [w, h], [0, h]], atol=1e-6), c["name"]
        assert np.allclose(c["centre_m"], plant.camera(c["name"]).position_m, atol=1e-9)
    assert s["limits"]["axis_tolerance_rad"] == axis_tolerance_rad(plant) == 2 * 0.04 / 4.0  # mosaic-30m: 40 mm, 4 m


def test_cable_shapes_end_at_the_attachments_and_sag():
    plant = load_plant("mosaic-30m")
    T = stow_pose(plant)
    T[:3, 3] += [1.0, -0.5, 4.0]
    pts = np.array(CableShapes(plant, points=21).at(T))
    A = plant.attachment_points_m @ T[:3, :3].T + T[:3, 3]
    assert pts.shape == (8, 21, 3) and np.allclose(pts[:, -1], A, atol=1e-3)
    from cabletrack.cdpr import inverse_kinematics

    r = inverse_kinematics(plant, T, model="catenary")
    h = np.linalg.norm(pts[:, :, :2] - pts[:, :1, :2], axis=-1)  # the chord's height at each point's horizontal distance
    chord_z = pts[:, :1, 2] + h / h[:, -1:] * (pts[:, -1:, 2] - pts[:, :1, 2])
    # the largest vertical distance below the chord, from the points, is cdpr's sag (within the 21-point sampling)
    assert np.allclose((chord_z - pts[:, :, 2]).max(axis=1), r.sag_m, rtol=0.02, atol=2e-3)
    assert CableShapes(plant).at(None) is None

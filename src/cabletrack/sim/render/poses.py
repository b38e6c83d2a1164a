"""What a view is rendered at: the receiver's pose for a sun vector, the sun at a time, the camera.
"""

from __future__ import annotations

import numpy as np

from cabletrack.camera import CameraModel, camera_from_plant


def receiver_pose(plant, sun_vector) -> tuple[np.ndarray, str]:
    """Target receiver pose T_W_R (4, 4) for a sun vector (3,), or the stow pose (axis vertical).

    Returns (T_W_R, reason): reason is '' when tracking, else why the receiver is stowed.
    """
    from cabletrack.optics import aim

    if sun_vector is not None:
        a = aim(plant, np.asarray(sun_vector, float)[None])
        if a.trackable[0]:
            return a.T_W_R[0], ""
        reason = str(a.reason[0])
    else:
        reason = "no sun"
    T = np.eye(4)
    T[:3, 3] = plant.receiver.stow_position_m
    return T, f"stowed: {reason}"


def sun_vector_at(plant, time) -> np.ndarray:
    """Sun vector (3,) in W at a time (ISO string, datetime or Timestamp; naive means UTC)."""
    import pandas as pd

    from cabletrack.sun import sun_vectors

    ts = pd.Timestamp(time)
    ts = ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")
    return sun_vectors(pd.DatetimeIndex([ts]), plant.site)[0]


def camera_of(plant, camera):
    if isinstance(camera, CameraModel):
        pc = next((c for c in plant.cameras if c.name == camera.name), None)
        return camera, pc
    if isinstance(camera, str):
        pc = plant.camera(camera)
        return camera_from_plant(pc), pc
    return camera_from_plant(camera), camera


def pixel_and_focal(cam: CameraModel, pc) -> tuple[float, float]:
    """Pixel pitch and focal length [m] of a camera from its plant entry ``pc`` (None: a 3.45 um
    pixel and the focal length that gives the model's fx)."""
    pixel = pc.pixel_size_m if pc is not None else 3.45e-6
    focal = pc.focal_length_m if pc is not None else cam.K[0, 0] * pixel
    return pixel, focal

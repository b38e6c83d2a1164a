"""Camera models (projection, unprojection, Jacobians) and camera file I/O.

See ``cabletrack.camera.models`` for the models and their equations, ``cabletrack.camera.io`` for the
OpenCV FileStorage YAML camera file, and docs/camera.md.
"""

from .io import read_camera_file, read_camera_network, write_camera_file
from .models import (
    MODELS,
    CameraModel,
    CameraSet,
    camera_from_plant,
    camera_set,
    cameras_from_plant,
    intrinsic_names,
    matlab_from_omnidir,
    omnidir_from_matlab,
    project_intrinsics,
)

__all__ = ["MODELS", "CameraModel", "CameraSet", "camera_from_plant", "camera_set", "cameras_from_plant",
           "intrinsic_names", "matlab_from_omnidir", "omnidir_from_matlab", "project_intrinsics",
           "read_camera_file", "read_camera_network", "write_camera_file"]

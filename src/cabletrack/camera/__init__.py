"""Camera models (projection, unprojection, Jacobians) and camera file I/O.

See ``cabletrack.camera.models`` for the models and their equations, ``cabletrack.camera.io`` for the
OpenCV FileStorage YAML camera file, and docs/camera.md.
"""

from .io import read_camera_file, write_camera_file
from .models import (
    MODELS,
    CameraModel,
    camera_from_plant,
    cameras_from_plant,
    matlab_from_omnidir,
    omnidir_from_matlab,
)

__all__ = ["MODELS", "CameraModel", "camera_from_plant", "cameras_from_plant", "matlab_from_omnidir",
           "omnidir_from_matlab", "read_camera_file", "write_camera_file"]

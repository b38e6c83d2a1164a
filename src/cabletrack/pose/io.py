"""The pose result file of DESIGN.md 'Files that users exchange'.

Pose result JSON: ``{"valid", "position_m", "quaternion_xyzw", "rotation_matrix", "covariance"
(6x6 over rotation vector then translation), "cameras_used", "leds_used", "rms_px", "reason"}``.
The target layout CSV and the observations JSON / JSON Lines are read and written by
``cabletrack.exchange.targets`` and ``cabletrack.exchange.observations``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import write_text
from cabletrack.geometry.transforms import R_from_quat_xyzw, T_from_Rt


def pose_from_json(doc, where: str = "pose") -> np.ndarray:
    """T_W_R (4, 4) from a pose result object (``position_m`` and ``quaternion_xyzw`` or
    ``rotation_matrix``)."""
    if not isinstance(doc, dict) or doc.get("position_m") is None:
        raise ValueError(f"{where}: expected a pose object with 'position_m' and 'quaternion_xyzw' or 'rotation_matrix'")
    t = np.asarray(doc["position_m"], float)
    if doc.get("rotation_matrix") is not None:
        R = np.asarray(doc["rotation_matrix"], float)
    elif doc.get("quaternion_xyzw") is not None:
        q = np.asarray(doc["quaternion_xyzw"], float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
            raise ValueError(f"{where}: quaternion_xyzw must be 4 finite numbers, got {doc['quaternion_xyzw']}")
        R = R_from_quat_xyzw(q / np.linalg.norm(q))
    else:
        raise ValueError(f"{where}: the pose needs 'quaternion_xyzw' or 'rotation_matrix'")
    if t.shape != (3,) or R.shape != (3, 3) or not (np.all(np.isfinite(t)) and np.all(np.isfinite(R))):
        raise ValueError(f"{where}: position_m must be 3 numbers and rotation_matrix 3x3, all finite")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ValueError(f"{where}: rotation_matrix is not a rotation")
    return T_from_Rt(R, t)


def read_pose(path) -> np.ndarray:
    """T_W_R (4, 4) from a pose result JSON file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err.msg})") from None
    return pose_from_json(doc, where=str(path))


def write_pose_result(path, result, extra: dict | None = None) -> None:
    """Write a pose result JSON. A failed result never overwrites an existing file's valid pose."""
    path = Path(path)
    doc = result.to_json()
    if extra:
        doc.update(extra)
    if not result.valid and path.exists():
        try:
            if json.loads(path.read_text()).get("valid"):
                raise ValueError(f"{path} holds a valid pose; not overwriting it with an invalid one ({result.reason})")
        except json.JSONDecodeError:
            pass
    write_text(path, json.dumps(doc, indent=2) + "\n")

"""The calibration sweep's poses (``cabletrack cdpr calibration-trajectory``, read by ``simulate
--calibration``): one JSON object::

    {"kind": "cdpr-calibration-trajectory", "plant": "mosaic-30m", "hold_s": 300.0,
     "poses": [{"position_m": [x, y, z], "rotation_vector_rad": [rx, ry, rz], "gain_nat": g,
                "source": "2026-12-21T10:30:00Z"}, ...], ...}

- ``poses``: the receiver's poses ``T_W_R`` (W, docs/conventions.md) in visiting order; ``gain_nat``
  what each adds to the identification [nat] when chosen; ``source`` where the pose came from (the
  candidate aim pose's time); ``hold_s`` [s]: how long the receiver is held at each (the slew from
  the last one included). Other keys (the design's settings, versions) are kept for the record.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import atomic_path

__all__ = ["KIND", "write_trajectory", "read_trajectory"]

KIND = "cdpr-calibration-trajectory"


def write_trajectory(path, plant_name: str, T_W_R, hold_s: float, *, gains=None, sources=None, extra=None) -> Path:
    """Write poses T_W_R (k, 4, 4) with their hold time [s] (and gains [nat], sources) to path."""
    from cabletrack.geometry import rvec_from_R

    T_W_R = np.asarray(T_W_R, float).reshape(-1, 4, 4)
    poses = []
    for i, T in enumerate(T_W_R):
        q = {"position_m": T[:3, 3].tolist(), "rotation_vector_rad": rvec_from_R(T[:3, :3]).tolist()}
        if gains is not None:
            q["gain_nat"] = float(gains[i])
        if sources is not None:
            q["source"] = str(sources[i])
        poses.append(q)
    d = {"kind": KIND, "plant": plant_name, "hold_s": float(hold_s), "poses": poses, **(extra or {})}
    path = Path(path)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(d, indent=1) + "\n")
    return path


def read_trajectory(path) -> tuple[np.ndarray, float, dict]:
    """(T_W_R (k, 4, 4), hold_s [s], the whole object) of a trajectory file; ValueError names what is wrong."""
    from cabletrack.geometry import R_from_rvec

    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8-sig"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err})") from None
    if not isinstance(d, dict) or d.get("kind") != KIND:
        raise ValueError(f"{path}: expected {{\"kind\": \"{KIND}\", \"poses\": [...], \"hold_s\": ...}}")
    poses = d.get("poses")
    if not isinstance(poses, list) or not poses:
        raise ValueError(f"{path}: 'poses' must be a non-empty list")
    T = []
    for i, q in enumerate(poses):
        try:
            Tk = np.eye(4)
            Tk[:3, :3] = R_from_rvec(np.asarray(q["rotation_vector_rad"], float).reshape(3))
            Tk[:3, 3] = np.asarray(q["position_m"], float).reshape(3)
        except (KeyError, ValueError, TypeError) as err:
            raise ValueError(f"{path}: pose {i}: {type(err).__name__} {err} (expected position_m (3) and "
                             "rotation_vector_rad (3))") from None
        if not np.all(np.isfinite(Tk)):
            raise ValueError(f"{path}: pose {i} is not finite")
        T.append(Tk)
    try:
        hold = float(d.get("hold_s", 300.0))
    except (TypeError, ValueError):
        raise ValueError(f"{path}: hold_s must be a number of seconds, got {d.get('hold_s')!r}") from None
    if not (np.isfinite(hold) and hold > 0):
        raise ValueError(f"{path}: hold_s must be > 0, got {hold}")
    return np.array(T), hold, d

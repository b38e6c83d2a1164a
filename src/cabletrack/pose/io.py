"""Files of the pose package, exactly as DESIGN.md 'Files that users exchange' defines them.

- Target layout CSV: header ``id,x_m,y_m,z_m`` (LEDs in R; reference targets in W).
- Observations of one frame, JSON: ``{"time": ISO-8601 or null, "cameras": {"<name>": [[x, y], ...]}}``
  with optional ``[x, y, sigma_px]`` or ``[x, y, sigma_px, id]`` per blob (sigma may be null);
  a sequence of frames is JSON Lines, one such object per line.
- Pose result JSON: ``{"valid", "position_m", "quaternion_xyzw", "rotation_matrix", "covariance"
  (6x6 over rotation vector then translation), "cameras_used", "leds_used", "rms_px", "reason"}``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import atomic_path, write_text
from cabletrack.geometry.transforms import R_from_quat_xyzw, T_from_Rt
from cabletrack.pose.scenario import Observations


def read_targets_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """Target ids (m,) int and positions (m, 3) [m] from a CSV with header ``id,x_m,y_m,z_m``."""
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        need = ["id", "x_m", "y_m", "z_m"]
        if reader.fieldnames is None or [h.strip() for h in reader.fieldnames][:4] != need:
            raise ValueError(f"{path}: the header must be 'id,x_m,y_m,z_m', got {reader.fieldnames}")
        ids, pos = [], []
        for k, row in enumerate(reader, start=2):
            try:
                ids.append(int(row["id"]))
                pos.append([float(row["x_m"]), float(row["y_m"]), float(row["z_m"])])
            except (TypeError, ValueError):
                raise ValueError(f"{path}, line {k}: expected an integer id and three numbers, got {dict(row)}") from None
    pos = np.array(pos, float).reshape(-1, 3)
    if not np.all(np.isfinite(pos)):
        raise ValueError(f"{path}: target positions must be finite")
    if len(set(ids)) != len(ids):
        raise ValueError(f"{path}: target ids must be unique, got {ids}")
    return np.array(ids, int), pos


def write_targets_csv(path, ids, positions_m) -> None:
    """Write a target layout CSV (``id,x_m,y_m,z_m``)."""
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["id", "x_m", "y_m", "z_m"])
        for i, p in zip(np.asarray(ids, int), np.asarray(positions_m, float).reshape(-1, 3)):
            w.writerow([int(i), *(f"{v:.6f}" for v in p)])


def observations_from_json(doc, *, id_to_index: dict[int, int] | None = None, where: str = "observations") -> Observations:
    """An ``Observations`` from a parsed JSON object of one frame.

    ``id_to_index`` maps the file's LED ids to row indices of the layout (default: id == index).
    Raises ``ValueError`` naming the offending entry.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("cameras"), dict):
        raise ValueError(f"{where}: expected an object with a 'cameras' map of camera name -> [[x, y], ...]")
    time = doc.get("time")
    if time is not None and not isinstance(time, str):
        raise ValueError(f"{where}: 'time' must be an ISO-8601 string or null, got {time!r}")
    obs = Observations(uv={}, sigma_px={}, ids={}, time=time)
    for name, blobs in doc["cameras"].items():
        if not isinstance(blobs, list):
            raise ValueError(f"{where}: camera {name!r}: expected a list of blobs [x, y(, sigma_px(, id))]")
        uv, sig, ids = [], [], []
        for j, b in enumerate(blobs):
            if not isinstance(b, (list, tuple)) or not 2 <= len(b) <= 4:
                raise ValueError(f"{where}: camera {name!r}, blob {j}: expected [x, y], [x, y, sigma_px] or "
                                 f"[x, y, sigma_px, id], got {b!r}")
            try:
                x = float("nan") if b[0] is None else float(b[0])
                y = float("nan") if b[1] is None else float(b[1])
                s = float("nan") if len(b) < 3 or b[2] is None else float(b[2])
            except (TypeError, ValueError):
                raise ValueError(f"{where}: camera {name!r}, blob {j}: coordinates must be numbers, got {b!r}") from None
            if len(b) == 4 and b[3] is not None:
                if not isinstance(b[3], int) or isinstance(b[3], bool):
                    raise ValueError(f"{where}: camera {name!r}, blob {j}: the id must be an integer, got {b[3]!r}")
                i = b[3] if id_to_index is None else id_to_index.get(b[3], -2)
            else:
                i = -1
            uv.append((x, y))
            sig.append(s)
            ids.append(i)
        obs.uv[name] = np.array(uv, float).reshape(-1, 2)
        obs.sigma_px[name] = np.array(sig, float)
        if any(i != -1 for i in ids):
            obs.ids[name] = np.array(ids, int)
    return obs


def observations_to_json(obs: Observations, *, index_to_id=None, with_ids: bool = False) -> dict:
    """The JSON object of one frame (blobs ``[x, y, sigma_px]``, plus the id when ``with_ids``)."""
    cams = {}
    for name, uv in obs.uv.items():
        sig = obs.sigma_px.get(name, np.full(len(uv), np.nan))
        ids = obs.ids.get(name, obs.truth_led.get(name) if with_ids else None)
        rows = []
        for j, (x, y) in enumerate(np.asarray(uv, float)):
            row = [round(float(x), 4), round(float(y), 4)]
            s = float(sig[j])
            row.append(round(s, 4) if math.isfinite(s) else None)
            if with_ids and ids is not None:
                i = int(ids[j])
                row.append(None if i < 0 else (int(index_to_id[i]) if index_to_id is not None else i))
            rows.append(row)
        cams[name] = rows
    return {"time": obs.time, "cameras": cams}


def read_observations(path, **kwargs) -> list[Observations]:
    """Frames from a JSON file (one frame) or a JSON Lines file (one frame per line)."""
    path = Path(path)
    text = path.read_text()
    try:
        doc = json.loads(text)
        return [observations_from_json(doc, where=str(path), **kwargs)]
    except json.JSONDecodeError:
        pass
    frames = []
    for k, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}, line {k}: not JSON ({err.msg})") from None
        frames.append(observations_from_json(doc, where=f"{path}, line {k}", **kwargs))
    return frames


def write_observations(path, frames, **kwargs) -> None:
    """One frame as JSON, several as JSON Lines (``kwargs`` as ``observations_to_json``)."""
    frames = list(frames)
    path = Path(path)
    if len(frames) == 1 and path.suffix != ".jsonl":
        text = json.dumps(observations_to_json(frames[0], **kwargs))
    else:
        text = "\n".join(json.dumps(observations_to_json(f, **kwargs)) for f in frames)
    _atomic_write(path, text + "\n")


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


def _atomic_write(path: Path, text: str) -> None:
    write_text(path, text)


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
    _atomic_write(path, json.dumps(doc, indent=2) + "\n")

"""Stability of a camera's intrinsic calibration across sessions (time, housing temperature).

Each session's camera model is compared with a reference session by projecting the same world
points, a set that replicates what the camera sees in the plant: the receiver's LEDs along its
year's trajectory (``cabletrack.optics.year_trajectory``), placed with the camera's pose from the
plant. For each session: the maximum and RMS difference of the projections in x and in y [px],
over the points that both models image inside the image.

The comparison holds the camera pose fixed: it measures how far the intrinsics alone move the
image of the working volume, which is what a re-calibration would change in the pose estimate.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from cabletrack.camera import CameraModel, camera_from_plant, read_camera_file

log = logging.getLogger(__name__)

SESSION_COLUMNS = ("path", "time", "housing_temperature_c")


@dataclass
class Session:
    name: str
    camera: CameraModel
    time: pd.Timestamp | None
    housing_temperature_c: float


@dataclass
class StabilityResult:
    """Per-session differences from the reference (arrays in session order) and the record."""

    sessions: list[str]
    times: list[Any]
    housing_temperature_c: np.ndarray
    max_dx_px: np.ndarray
    max_dy_px: np.ndarray
    rms_dx_px: np.ndarray
    rms_dy_px: np.ndarray
    n_points: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def rows(self) -> list[dict[str, Any]]:
        return [{"session": s, "time": t, "housing_temperature_c": float(T), "max_dx_px": float(a),
                 "max_dy_px": float(b), "rms_dx_px": float(c), "rms_dy_px": float(d), "n_points": int(n)}
                for s, t, T, a, b, c, d, n in zip(self.sessions, self.times, self.housing_temperature_c,
                                                  self.max_dx_px, self.max_dy_px, self.rms_dx_px, self.rms_dy_px,
                                                  self.n_points)]


def read_sessions(csv_path, camera_name: str | None = None) -> list[Session]:
    """Sessions from a CSV with header ``path,time,housing_temperature_c``.

    ``path`` is a camera file (relative paths are relative to the CSV's folder); ``time`` is
    ISO-8601 (UTC if no zone is given) or empty; the temperature is in degrees Celsius. In a
    network file the camera named ``camera_name`` is taken. Raises ValueError naming the row.
    """
    csv_path = Path(csv_path)
    if not csv_path.is_file():
        raise ValueError(f"sessions file {str(csv_path)!r} does not exist")
    try:
        df = pd.read_csv(csv_path, dtype={"path": str}, keep_default_na=False)
    except Exception as err:  # pandas raises several types for malformed CSV
        raise ValueError(f"sessions file {str(csv_path)!r} is not a readable CSV: {err}") from None
    missing = [c for c in SESSION_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"sessions file {str(csv_path)!r} lacks the columns {missing}; expected a header "
                         f"{','.join(SESSION_COLUMNS)}")
    if df.empty:
        raise ValueError(f"sessions file {str(csv_path)!r} lists no session")
    out = []
    for i, row in df.iterrows():
        where = f"sessions file {str(csv_path)!r}, row {i + 2}"
        p = Path(str(row["path"]))
        if not p.is_absolute():
            p = csv_path.parent / p
        cam = pick_camera(read_camera_file(p), camera_name, str(p))
        t = None
        if str(row["time"]).strip():
            try:
                t = pd.Timestamp(str(row["time"]))
            except ValueError:
                raise ValueError(f"{where}: time {row['time']!r} is not ISO-8601") from None
            if t.tzinfo is None:  # the session's zone is not ours to guess (UTC? the site's? the laptop's?)
                raise ValueError(f"{where}: time {row['time']!r} has no UTC offset; expected ISO-8601 with its "
                                 "offset, e.g. 2026-03-01T09:30:00+01:00 or ...Z")
            t = t.tz_convert("UTC")
        try:
            temp = float(row["housing_temperature_c"])
        except ValueError:
            raise ValueError(f"{where}: housing_temperature_c {row['housing_temperature_c']!r} is not a number") from None
        if not -60 <= temp <= 150:
            raise ValueError(f"{where}: housing_temperature_c {temp} is outside -60..150 degC")
        out.append(Session(p.stem, cam, t, temp))
    return out


def pick_camera(cams: Sequence[CameraModel], name: str | None, where: str) -> CameraModel:
    """The camera named ``name`` in a file's cameras; a single-camera file's only camera whatever its name
    (a session file of one camera is often named after the session)."""
    if len(cams) == 1:
        return cams[0]
    for c in cams:
        if c.name == name:
            return c
    raise ValueError(f"{where}: no camera named {name!r}; it has {[c.name for c in cams]}")


def plant_points_for_camera(plant, camera_name: str, *, step: str = "1h", year: int = 2026):
    """World points (n, 3) [m] of the receiver's LEDs along its year's trajectory, and the camera's
    plant pose T_C_W (4, 4). Only trackable times (``year_trajectory``)."""
    from cabletrack.optics import year_trajectory

    pc = plant.camera(camera_name)
    times, aim = year_trajectory(plant, step=step, year=year)
    leds = plant.led_positions_m
    T = np.asarray(aim.T_W_R)
    if T.shape[0] == 0:
        raise ValueError(f"plant {plant.name!r} has no trackable time in {year} at step {step}")
    p_W = np.einsum("tij,nj->tni", T[:, :3, :3], leds) + T[:, None, :3, 3]
    return p_W.reshape(-1, 3), camera_from_plant(pc).T_C_W, len(times)


def compare_sessions(reference: CameraModel, sessions: Sequence[Session], points_W, T_C_W) -> StabilityResult:
    """Projection differences of each session from the reference, for world points (n, 3) [m]
    seen from pose ``T_C_W`` (4, 4). Points count where the reference images them inside the image
    and the session images them too."""
    points_W = np.asarray(points_W, dtype=float)
    ref = reference.with_pose(T_C_W)
    uv_r, ok_r = ref.project(points_W, within_image=True)
    if not ok_r.any():
        raise ValueError(f"camera {reference.name!r} sees none of the {len(points_W)} points from the plant pose")
    rows = {k: [] for k in ("mx", "my", "rx", "ry", "n")}
    for s in sessions:
        if s.camera.image_size != reference.image_size:
            raise ValueError(f"session {s.name!r}: image size {s.camera.image_size} differs from the reference's "
                             f"{reference.image_size}")
        uv_s, ok_s = s.camera.with_pose(T_C_W).project(points_W)
        ok = ok_r & ok_s
        d = uv_s[ok] - uv_r[ok]
        if not len(d):
            vals = (math.nan,) * 4
        else:
            vals = (np.max(np.abs(d[:, 0])), np.max(np.abs(d[:, 1])), np.sqrt(np.mean(d[:, 0] ** 2)),
                    np.sqrt(np.mean(d[:, 1] ** 2)))
        for k, v in zip(("mx", "my", "rx", "ry"), vals):
            rows[k].append(float(v))
        rows["n"].append(int(ok.sum()))
    return StabilityResult(
        sessions=[s.name for s in sessions], times=[s.time for s in sessions],
        housing_temperature_c=np.array([s.housing_temperature_c for s in sessions]),
        max_dx_px=np.array(rows["mx"]), max_dy_px=np.array(rows["my"]), rms_dx_px=np.array(rows["rx"]),
        rms_dy_px=np.array(rows["ry"]), n_points=np.array(rows["n"]),
        info={"points_total": int(len(points_W)), "points_in_reference_image": int(ok_r.sum())})


def stability_study(reference_path, sessions_csv, plant, camera_name: str, *, step: str = "1h",
                    year: int = 2026) -> StabilityResult:
    """The whole study from files: reference camera file, sessions CSV, plant and camera name."""
    ref = pick_camera(read_camera_file(reference_path), camera_name, str(reference_path))
    sessions = read_sessions(sessions_csv, camera_name)
    points, T_C_W, n_times = plant_points_for_camera(plant, camera_name, step=step, year=year)
    res = compare_sessions(ref, sessions, points, T_C_W)
    res.info.update({"reference": str(reference_path), "sessions_csv": str(sessions_csv), "plant": plant.name,
                     "camera": camera_name, "trajectory_step": step, "year": year, "trajectory_times": n_times,
                     "leds": int(len(plant.led_positions_m))})
    return res


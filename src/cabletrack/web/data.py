"""The page's data: one row per control cycle, live (from a Snapshot) or recorded (a telemetry
database, a ``simulate`` folder), in one form the page draws alike.

A row (JSON)::

    t            the cycle's time [s since the epoch, UTC]
    cycle        the cycle's number
    state        IDLE | TRACKING | HOLD | STOW | ESTOP
    target       [x, y, z, qx, qy, qz, qw] the target pose T_W_R [m, unit quaternion] (or null)
    measured     the measured pose, same form (null: no valid measurement)
    truth        the twin's true pose (null: not a twin, or not recorded)
    position_error_m, axis_error_rad   the receiver against the target (``error_of`` says which
                 receiver: the measured one for the plant's telemetry, the true one for simulate)
    sigma_m      the measurement's position uncertainty [m] (``sigma_of`` says which)
    tensions_n   per cable, the order of the scene's cables [N] (or null)
    wind_m_s     wind speed [m/s] (or null: not recorded)

A history is the same fields as columns (lists over the cycles), with ``events`` (id, time as ISO
text, kind, from_state, to_state, reason), ``shapes`` (the cables' shapes at some of the cycles:
``index`` into the columns and ``cables`` per index), and ``tables`` (the settings and figures as
readable tables: title, rows of [name, value]).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cabletrack.geometry.transforms import R_from_quat_xyzw, quat_xyzw_from_R

__all__ = ["ROW_FIELDS", "pose7", "row_from_snapshot", "history_from_telemetry", "history_from_simulate",
           "load_history", "HistoryError", "SHAPE_INSTANTS"]

ROW_FIELDS = ("t", "cycle", "state", "target", "measured", "truth", "position_error_m", "axis_error_rad",
              "sigma_m", "tensions_n", "wind_m_s")
SHAPE_INSTANTS = 48  # cycles of a recording whose cables' shapes are computed for the 3D view


class HistoryError(ValueError):
    """A recording the page cannot show; the message says what was wrong and what was expected."""


def _f(x, nd: int = 6):
    """A finite float rounded to ``nd`` decimals, or None."""
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def pose7(T) -> list | None:
    """[x, y, z, qx, qy, qz, qw] of a pose (4, 4) [m], or None."""
    if T is None:
        return None
    T = np.asarray(T, float)
    if not np.all(np.isfinite(T)):
        return None
    return [round(float(v), 6) for v in (*T[:3, 3], *quat_xyzw_from_R(T[:3, :3]))]


def row_from_snapshot(snap) -> dict:
    """The row of a live :class:`~cabletrack.runtime.status.Snapshot` (module docstring)."""
    return {"t": snap.time.timestamp(), "cycle": snap.cycle, "state": snap.state,
            "target": pose7(snap.target_T_W_R),
            "measured": pose7(snap.measured_T_W_R) if snap.measured_valid else None,
            "truth": pose7(snap.true_T_W_R), "position_error_m": _f(snap.position_error_m, 9),
            "axis_error_rad": _f(snap.axis_error_rad, 9), "sigma_m": _f(snap.position_sigma_m, 9),
            "tensions_n": None if snap.tensions_n is None else [_f(v, 1) for v in snap.tensions_n],
            "wind_m_s": _f(snap.wind_m_s, 3)}


def _flat(d, prefix: str = "") -> list:
    """Rows [dotted key, readable value] of a nested dict (lists of numbers as one line)."""
    rows = []
    for k, v in (d or {}).items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            rows += _flat(v, key + ".")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, x in enumerate(v):
                rows += _flat(x, f"{key}[{i}].")
        elif isinstance(v, float):
            rows.append([key, f"{v:.6g}"])
        elif isinstance(v, list):
            rows.append([key, ", ".join(f"{x:.6g}" if isinstance(x, float) else str(x) for x in v)])
        else:
            rows.append([key, "" if v is None else str(v)])
    return rows


def _empty_columns(n: int) -> dict:
    return {k: [None] * n for k in ROW_FIELDS}


def _shapes(plant, cols: dict, kinematics: str = "catenary") -> dict:
    """The cables' shapes at up to SHAPE_INSTANTS cycles spread over the recording (at the true pose
    when recorded, else the measured one, else the target)."""
    from .scene import CableShapes

    n = len(cols["t"])
    if n == 0 or not plant.has_cable_robot:
        return {"index": [], "cables": []}
    cs = CableShapes(plant, kinematics=kinematics)
    idx, out = [], []
    for i in np.unique(np.linspace(0, n - 1, min(n, SHAPE_INSTANTS)).round().astype(int)):
        p = cols["truth"][i] or cols["measured"][i] or cols["target"][i]
        if p is None:
            continue
        T = np.eye(4)
        T[:3, :3] = R_from_quat_xyzw(np.asarray(p[3:], float))
        T[:3, 3] = p[:3]
        s = cs.at(T)
        if s is not None:
            idx.append(int(i))
            out.append(s)
    return {"index": idx, "cables": out}


def _pose_rows(df, prefix: str, valid=None) -> list:
    cols = [f"{prefix}_{c}_m" for c in "xyz"] + [f"{prefix}_q{c}" for c in "xyzw"]
    a = df[cols].to_numpy(float)
    ok = np.all(np.isfinite(a), axis=1) if valid is None else (valid & np.all(np.isfinite(a), axis=1))
    return [[round(float(v), 6) for v in r] if k else None for r, k in zip(a, ok)]


def history_from_telemetry(path, *, shapes: bool = True) -> tuple[dict, object]:
    """The history of a telemetry database and its Plant (from the provenance's configuration)."""
    from cabletrack.plant import PlantError, load_plant
    from cabletrack.pose.solve import pose_error
    from cabletrack.runtime.summary import summarize
    from cabletrack.runtime.telemetry import TelemetryError, read_cycles, read_events, read_meta, read_truth

    try:
        meta = read_meta(path)
        df, ev, truth = read_cycles(path), read_events(path), read_truth(path)
    except TelemetryError as err:
        raise HistoryError(str(err)) from None
    prov = meta.get("provenance") or {}
    settings = prov.get("settings") or {}
    plant_name = (settings.get("config") or {}).get("plant")
    if not plant_name:
        raise HistoryError(f"{path}: the telemetry's provenance names no plant (settings.config.plant)")
    try:
        plant = load_plant(plant_name)
    except PlantError as err:
        raise HistoryError(f"{path}: its plant {plant_name!r} cannot be loaded: {err}") from None
    n = len(df)
    cols = _empty_columns(n)
    cols["t"] = [round(t.timestamp(), 3) for t in df["time_utc"]]
    cols["cycle"] = [int(c) for c in df["cycle"]]
    cols["state"] = [str(s) for s in df["state"]]
    valid = df["measured_valid"].fillna(False).to_numpy(bool)
    cols["target"] = _pose_rows(df, "target")
    cols["measured"] = _pose_rows(df, "measured", valid)
    if truth is not None:
        by_cycle = {int(c): r for c, r in zip(truth["cycle"], _pose_rows(truth.rename(
            columns={f"{c}": f"t_{c}" for c in ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")}), "t"))}
        cols["truth"] = [by_cycle.get(c) for c in cols["cycle"]]
    # the measured receiver against the target (what the plant knows), as the live page's
    for i, (m, t) in enumerate(zip(cols["measured"], cols["target"])):
        if m is None or t is None:
            continue
        Tm, Tt = np.eye(4), np.eye(4)
        Tm[:3, :3], Tm[:3, 3] = R_from_quat_xyzw(np.asarray(m[3:])), m[:3]
        Tt[:3, :3], Tt[:3, 3] = R_from_quat_xyzw(np.asarray(t[3:])), t[:3]
        e = pose_error(Tm, Tt)
        cols["position_error_m"][i] = _f(e["position_m"], 9)
        cols["axis_error_rad"][i] = _f(e["axis_rad"], 9)
    for i, (cov, ok) in enumerate(zip(df["measured_covariance"], valid)):
        if ok and cov is not None:
            cols["sigma_m"][i] = _f(np.sqrt(np.trace(np.asarray(cov)[3:, 3:])), 9)
    cols["tensions_n"] = [None if a is None else [_f(v, 1) for v in a] for a in df["tensions_n"]]
    events = [{"id": int(r.event), "time": r.time_utc.isoformat(), "kind": r.kind, "from_state": r.from_state,
               "to_state": r.to_state, "reason": r.reason} for r in ev.itertuples()]
    summary = summarize(path)
    tables = [{"title": "Recording", "rows": [["file", str(path)], ["created (UTC)", str(meta.get("created_utc"))],
                                              ["schema version", str(meta.get("schema_version"))],
                                              ["cables", ", ".join(meta.get("cables") or [])],
                                              ["command", str(prov.get("command", ""))]]},
              {"title": "Figures (from the telemetry alone)",
               "rows": _flat({k: v for k, v in summary.items() if k not in ("cables", "latency_s")})},
              {"title": "Latency per stage [s]", "rows": _flat(summary.get("latency_s") or {})},
              {"title": "Settings", "rows": _flat(settings)},
              {"title": "Versions", "rows": _flat({k: v for k, v in prov.items() if k not in ("settings", "command")})}]
    hist = {**cols, "source": str(path), "error_of": "measured", "sigma_of": "sqrt(trace) of the position covariance",
            "events": events, "tables": tables,
            "kinematics": settings.get("kinematics", "catenary")}
    hist["shapes"] = _shapes(plant, cols, hist["kinematics"]) if shapes else {"index": [], "cables": []}
    return hist, plant


def history_from_simulate(folder, *, shapes: bool = True) -> tuple[dict, object]:
    """The history of a ``simulate`` output folder (summary.json and arrays_closed.npz; the open
    loop's position error too when it ran) and its Plant."""
    from cabletrack.plant import PlantError, load_plant
    from cabletrack.sim.run_folder import RunFolderError, read_run

    try:
        run = read_run(folder)
    except RunFolderError as err:
        raise HistoryError(str(err)) from None
    summary, arrays, opened = run.summary, run.closed, run.open
    inputs = summary.get("inputs") or {}
    source = ((summary.get("provenance") or {}).get("inputs") or [inputs.get("plant")])[0]
    try:
        plant = load_plant(source if isinstance(source, str) else inputs.get("plant"))
    except PlantError:
        try:
            plant = load_plant(inputs.get("plant"))
        except PlantError as err:
            raise HistoryError(f"{folder}: its plant {inputs.get('plant')!r} cannot be loaded: {err}") from None
    return history_from_arrays(arrays, summary, plant, opened=opened, source=str(folder), shapes=shapes), plant


def history_from_arrays(a: dict, summary: dict, plant, *, opened: dict | None = None, source: str = "",
                        shapes: bool = True) -> dict:
    """The history of a simulated day's arrays (``sim.runner.ARRAYS`` and ``times_utc``) and its summary."""
    import pandas as pd

    from cabletrack.optics.aim import pose_from_center_axis

    times = pd.to_datetime(np.asarray(a["times_utc"]).astype(str), utc=True)
    n = len(times)
    cols = _empty_columns(n)
    cols["t"] = [round(t.timestamp(), 3) for t in times]
    cols["cycle"] = list(range(n))
    mode = np.asarray(a["mode"]).astype(str)
    cols["state"] = ["TRACKING" if m == "track" else "STOW" for m in mode]

    def poses(center, axis, ok=None):
        out = []
        for k in range(n):
            c, x = center[k], axis[k]
            if (ok is not None and not ok[k]) or not (np.all(np.isfinite(c)) and np.all(np.isfinite(x))):
                out.append(None)
            else:
                out.append(pose7(pose_from_center_axis(c, x)))
        return out

    cols["target"] = poses(a["target_center_m"], a["target_axis"])
    cols["truth"] = poses(a["true_center_m"], a["true_axis"])
    ok = np.asarray(a["meas_valid"], bool)
    cols["measured"] = poses(a["meas_center_m"], a["true_axis"], ok)  # simulate keeps the measured centre only
    track = (mode == "track") & ~np.asarray(a["rate_limited"], bool)
    cols["position_error_m"] = [_f(v) if k else None for v, k in zip(a["position_error_m"], track)]
    cols["axis_error_rad"] = [_f(v) if k else None for v, k in zip(a["axis_error_rad"], track)]
    cols["sigma_m"] = [_f(v) if k else None for v, k in zip(a["meas_sigma_m"], ok)]
    cols["tensions_n"] = [[_f(v, 1) for v in r] for r in np.asarray(a["tensions_n"], float)]
    cols["wind_m_s"] = [_f(v, 3) for v in np.linalg.norm(np.asarray(a["wind_m_s"], float), axis=1)]
    t0 = times[0] if n else None
    events = []
    for i, e in enumerate(summary.get("events") or []):
        when = (t0 + pd.Timedelta(seconds=float(e["t_s"]))).isoformat() if t0 is not None else None
        events.append({"id": i + 1, "time": when, "kind": e.get("kind", ""), "from_state": None, "to_state": None,
                       "reason": e.get("message", "")})
    figures = {k: v for k, v in summary.items() if not isinstance(v, (dict, list)) and k != "report"}
    tables = [{"title": "Figures (closed loop)", "rows": _flat(figures)}]
    if isinstance(summary.get("open_loop"), dict):
        tables.append({"title": "Figures (open loop, same seed)",
                       "rows": _flat({k: v for k, v in summary["open_loop"].items() if not isinstance(v, (dict, list))})})
    tables += [{"title": "Inputs", "rows": _flat(summary.get("inputs") or {})},
               {"title": "Settings", "rows": _flat(summary.get("settings") or {})},
               {"title": "The twin's drawn errors", "rows": _flat(summary.get("twin") or {})},
               {"title": "Versions", "rows": _flat({k: v for k, v in (summary.get("provenance") or {}).items()
                                                     if k != "settings"})}]
    hist = {**cols, "source": source, "error_of": "true", "sigma_of": "largest axis sigma of the measured position",
            "events": events, "tables": tables, "kinematics": (summary.get("inputs") or {}).get("kinematics", "catenary")}
    if opened is not None and len(opened.get("position_error_m", [])) == n:
        otrack = (np.asarray(opened["mode"]).astype(str) == "track") & ~np.asarray(opened["rate_limited"], bool)
        hist["open_position_error_m"] = [_f(v) if k else None for v, k in zip(opened["position_error_m"], otrack)]
    hist["shapes"] = _shapes(plant, cols, hist["kinematics"]) if shapes else {"index": [], "cables": []}
    return hist


def load_history(path, *, shapes: bool = True) -> tuple[dict, object]:
    """A recording's history and Plant: a telemetry database file, or a ``simulate`` output folder
    (summary.json with arrays_closed.npz; a telemetry database inside it is used when there is none)."""
    p = Path(path)
    if p.is_dir():
        from cabletrack.sim.run_folder import is_run_folder

        if is_run_folder(p):
            return history_from_simulate(p, shapes=shapes)
        dbs = sorted([*p.glob("*.db"), *p.glob("*.sqlite")])
        if len(dbs) == 1:
            return history_from_telemetry(dbs[0], shapes=shapes)
        raise HistoryError(f"{p}: expected a simulate output folder (summary.json, arrays_closed.npz) or one "
                           f"telemetry database (*.db, *.sqlite), found {len(dbs)} databases and no summary")
    if p.is_file():
        return history_from_telemetry(p, shapes=shapes)
    raise HistoryError(f"{p}: no such file or folder (expected a telemetry database or a simulate output folder)")

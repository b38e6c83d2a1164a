"""The summary figures of a run, from its telemetry database alone.

What the telemetry holds is what the plant knows: the target and the measured pose, not the truth.
So the tracking figures here are *measured* deviations from the target (``measured_position_
deviation_*``: |p_measured - p_target|, over the cycles with a valid measurement and a target),
which equal the true tracking error to within the measurement's own uncertainty (reported beside
them as ``position_sigma_p95_m``, the 3-D standard deviation sqrt(trace) of the covariance's
translation block). A twin run also records the twin's true pose (the ``truth`` table); then the
summary adds ``simulate``'s figures (``true``: position_error_p50_m / p95_m / max_m, axis_error_p95_rad,
measurement_error_p50_m / p95_m), with ``simulate``'s definitions: errors against the target over the
TRACKING cycles that were not slewing (between a ``slew`` event and the next ``on-target``: the
winches' rate limits cut the step), the measurement error over the valid measurements of TRACKING
cycles against the truth they saw. The truth of a cycle is the true pose at its time, before its own
command moved the receiver (schema version 2: the twin's drives take time to move): the pose a
command brought the receiver to is therefore the next cycle's truth, and a cycle's frames saw its
own. (Version 1 recorded the pose after the command: there it is the cycle's own truth, and the
frames saw the previous cycle's.)
"""

from __future__ import annotations

import math

import numpy as np

from cabletrack.geometry.transforms import R_from_quat_xyzw

from .telemetry import read_cycles, read_events, read_meta, read_truth

__all__ = ["summarize"]


def _pct(x: np.ndarray, q: float) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else None


def _poses(df, prefix: str):
    p = df[[f"{prefix}_{c}_m" for c in "xyz"]].to_numpy(float)
    q = df[[f"{prefix}_q{c}" for c in "xyzw"]].to_numpy(float)
    return p, q


def summarize(path) -> dict:
    """The summary of a telemetry database (a JSON-able dict):

    cycles, start_utc, end_utc, duration_s [s], cycle_rate_hz (cycles per second of the run's
    time) [Hz], cycle_interval_p50_s / _max_s [s]; state_seconds and state_fraction per state (each
    cycle's state holds until the next cycle); events per kind and transitions (from -> to counts);
    measurement_valid_fraction (of the cycles that had a measurement); measured_position_deviation_
    p50_m / p95_m / max_m [m] and measured_axis_deviation_p95_rad [rad] (module docstring);
    position_sigma_p95_m [m]; latency_s: per stage {p50, p99, max} [s]; schema_version, cables.
    """
    meta = read_meta(path)
    df = read_cycles(path)
    ev = read_events(path)
    out: dict = {"schema_version": meta["schema_version"], "cables": meta.get("cables", []), "cycles": int(len(df))}
    if len(df):
        t = (df["time_utc"] - df["time_utc"].iloc[0]).dt.total_seconds().to_numpy()  # [s] since the first cycle
        dt = np.diff(t)
        duration = float(t[-1] - t[0])
        out.update(start_utc=df["time_utc"].iloc[0].isoformat(), end_utc=df["time_utc"].iloc[-1].isoformat(),
                   duration_s=duration, cycle_rate_hz=(len(df) - 1) / duration if duration > 0 else None,
                   cycle_interval_p50_s=_pct(dt, 50), cycle_interval_max_s=float(dt.max()) if dt.size else None)
        held = np.append(dt, 0.0)  # the last cycle's state holds for no measured time
        states = df["state"].to_numpy()
        secs = {s: float(held[states == s].sum()) for s in dict.fromkeys(states)}
        out["state_seconds"] = secs
        out["state_fraction"] = {s: (v / duration if duration > 0 else None) for s, v in secs.items()}
        had = df["measured_valid"].notna().to_numpy()
        valid = df["measured_valid"].fillna(False).to_numpy(bool)
        out["measurement_valid_fraction"] = float(valid.sum() / had.sum()) if had.any() else None
        pt, qt = _poses(df, "target")
        pm, qm = _poses(df, "measured")
        use = valid & np.isfinite(pt).all(1) & np.isfinite(pm).all(1)
        dev = np.linalg.norm(pm[use] - pt[use], axis=1)
        out["measured_position_deviation_p50_m"] = _pct(dev, 50)
        out["measured_position_deviation_p95_m"] = _pct(dev, 95)
        out["measured_position_deviation_max_m"] = float(dev.max()) if dev.size else None
        if use.any():
            zt = R_from_quat_xyzw(qt[use])[:, :, 2]
            zm = R_from_quat_xyzw(qm[use])[:, :, 2]
            ang = np.arccos(np.clip(np.sum(zt * zm, axis=1), -1.0, 1.0))
            out["measured_axis_deviation_p95_rad"] = _pct(ang, 95)
        else:
            out["measured_axis_deviation_p95_rad"] = None
        sig = [math.sqrt(np.trace(c[3:, 3:])) for c, v in zip(df["measured_covariance"], valid)
               if v and c is not None and np.all(np.isfinite(c[3:, 3:]))]
        out["position_sigma_p95_m"] = _pct(np.array(sig), 95)
        stages = dict.fromkeys(k for d in df["latency_s"] for k in d)
        out["latency_s"] = {}
        for s in stages:
            x = np.array([d.get(s, np.nan) for d in df["latency_s"]], float)
            out["latency_s"][s] = {"p50": _pct(x, 50), "p99": _pct(x, 99), "max": float(np.nanmax(x))}
    truth = read_truth(path)
    if truth is not None and len(df):
        out["true"] = _true_figures(df, ev, truth, after_command=meta["schema_version"] < 2)
    out["events"] = {str(k): int(v) for k, v in ev["kind"].value_counts().sort_index().items()}
    tr = ev[ev["kind"] == "transition"]
    out["transitions"] = {f"{a} -> {b}": int(n) for (a, b), n in
                          tr.groupby(["from_state", "to_state"]).size().sort_index().items()}
    return out


def _slewing(df, ev) -> np.ndarray:
    """(n,) bool: the cycles from a ``slew`` event to the next ``on-target`` (exclusive)."""
    flag = np.zeros(len(df), bool)
    marks = ev[ev["kind"].isin(["slew", "on-target"]) & ev["cycle"].notna()]
    on, since = False, 0
    pos = {c: i for i, c in enumerate(df["cycle"].to_numpy())}
    for kind, c in zip(marks["kind"], marks["cycle"].astype(int)):
        i = pos.get(c)
        if i is None:
            continue
        if on:
            flag[since:i] = True
        on, since = kind == "slew", i
    if on:
        flag[since:] = True
    return flag


def _true_figures(df, ev, truth, *, after_command: bool) -> dict:
    """simulate's error figures from the twin's truth (module docstring). after_command: the truth
    rows are the poses after each cycle's command (version 1), else before it (version 2)."""
    tr = df[["cycle"]].merge(truth, on="cycle", how="left")
    p_true = tr[["x_m", "y_m", "z_m"]].to_numpy(float)
    z_true = np.full_like(p_true, np.nan)
    have = np.isfinite(tr[["qx", "qy", "qz", "qw"]].to_numpy(float)).all(1)
    if have.any():
        z_true[have] = R_from_quat_xyzw(tr[["qx", "qy", "qz", "qw"]].to_numpy(float)[have])[:, :, 2]
    seen = np.vstack([np.full((1, 3), np.nan), p_true[:-1]]) if after_command else p_true
    if not after_command:  # the pose each command reached is the next cycle's truth
        p_true = np.vstack([p_true[1:], np.full((1, 3), np.nan)])
        z_true = np.vstack([z_true[1:], np.full((1, 3), np.nan)])
        have = np.append(have[1:], False)
    pt, qt = _poses(df, "target")
    track = (df["state"] == "TRACKING").to_numpy() & ~_slewing(df, ev) & np.isfinite(pt).all(1) & have
    pe = np.linalg.norm(p_true[track] - pt[track], axis=1)
    out = {"tracking_cycles": int(track.sum()), "position_error_p50_m": _pct(pe, 50),
           "position_error_p95_m": _pct(pe, 95), "position_error_max_m": float(pe.max()) if pe.size else None}
    if track.any():
        zt = R_from_quat_xyzw(qt[track])[:, :, 2]
        ang = np.arccos(np.clip(np.sum(zt * z_true[track], axis=1), -1.0, 1.0))
        out["axis_error_p95_rad"] = _pct(ang, 95)
    else:
        out["axis_error_p95_rad"] = None
    # a cycle measures the frames taken before its own command moved the receiver
    pm, _ = _poses(df, "measured")
    valid = (df["measured_valid"].fillna(False).to_numpy(bool) & (df["state"] == "TRACKING").to_numpy()
             & np.isfinite(seen).all(1))
    me = np.linalg.norm(pm[valid] - seen[valid], axis=1)
    out["measurement_error_p50_m"], out["measurement_error_p95_m"] = _pct(me, 50), _pct(me, 95)
    return out

"""Samples for the cable robot's self-calibration (``cabletrack cdpr identify``): JSON Lines.

The first line is a header, every other line one sample::

    {"kind": "cdpr-identify-samples", "cables": ["ne-upper", ...], "home_lengths_m": [...]}
    {"time": "2026-06-21T10:00:00Z", "position_m": [x, y, z], "rotation_vector_rad": [rx, ry, rz],
     "covariance": [[...6x6...]] or null, "lengths_m": [...], "tensions_n": [...], "temperature_c": 21.3}

- ``cables``: the plant's cable names in the order of every array below (checked against the plant).
- ``home_lengths_m``: each cable's paid-out length where its winch was homed (the drum error is zero).
- ``position_m``, ``rotation_vector_rad``: the measured pose ``T_W_R`` (W, docs/conventions.md).
- ``covariance``: the pose's 6x6 covariance over (rotation vector [rad], translation [m]), the pose
  result's; null: the reader's default sigmas apply.
- ``lengths_m``: the rope the drums paid out (drum angle times the nominal radius) [m];
  ``tensions_n``: the load cells' tensions at the attachments [N];
  ``temperature_c``: the cables' temperature [degC] or null (the plant's reference).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import atomic_path

__all__ = ["KIND", "read_samples", "write_samples"]

KIND = "cdpr-identify-samples"


def write_samples(path, samples, cables, times=None) -> Path:
    """Write a ``cdpr.identify.Samples`` (with its cable names (m,) and optional ISO times (n,)) to path."""
    from cabletrack.geometry import rvec_from_R

    path = Path(path)
    lines = [json.dumps({"kind": KIND, "cables": list(cables), "home_lengths_m": samples.home_lengths_m.tolist()})]
    for k in range(samples.n):
        T = samples.T_W_R[k]
        cov = None if samples.pose_covariance is None else samples.pose_covariance[k].tolist()
        lines.append(json.dumps({
            "time": None if times is None else str(times[k]), "position_m": T[:3, 3].tolist(),
            "rotation_vector_rad": rvec_from_R(T[:3, :3]).tolist(), "covariance": cov,
            "lengths_m": samples.lengths_m[k].tolist(), "tensions_n": samples.tensions_n[k].tolist(),
            "temperature_c": None if samples.temperature_c is None else float(samples.temperature_c[k])}))
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return path


def read_samples(path, cables):
    """Read a samples file for a plant whose cables are named ``cables`` (m,); returns
    (``cdpr.identify.Samples``, times (n,) list of str or None). ValueError names the line and key."""
    from cabletrack.cdpr.identify import Samples
    from cabletrack.geometry import R_from_rvec

    path = Path(path)
    rows = [ln for ln in path.read_text(encoding="utf-8-sig").splitlines() if ln.strip()]
    if not rows:
        raise ValueError(f"{path}: empty; expected a header line {{\"kind\": \"{KIND}\", ...}}")

    def load(i, text):
        try:
            return json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}, line {i + 1}: not JSON ({err})") from None

    head = load(0, rows[0])
    if not isinstance(head, dict) or head.get("kind") != KIND:
        raise ValueError(f"{path}, line 1: expected the header {{\"kind\": \"{KIND}\", \"cables\": ..., "
                         f"\"home_lengths_m\": ...}}")
    if list(head.get("cables", [])) != list(cables):
        raise ValueError(f"{path}: cables {head.get('cables')} do not match the plant's {list(cables)}")
    m = len(cables)
    T, cov, L, F, temp, times = [], [], [], [], [], []
    for i, text in enumerate(rows[1:], start=1):
        d = load(i, text)
        try:
            Tk = np.eye(4)
            Tk[:3, :3] = R_from_rvec(np.asarray(d["rotation_vector_rad"], float).reshape(3))
            Tk[:3, 3] = np.asarray(d["position_m"], float).reshape(3)
            Lk = np.asarray(d["lengths_m"], float).reshape(m)
            Fk = np.asarray(d["tensions_n"], float).reshape(m)
            c = d.get("covariance")
            cov.append(np.full((6, 6), np.nan) if c is None else np.asarray(c, float).reshape(6, 6))
        except (KeyError, ValueError, TypeError) as err:
            raise ValueError(f"{path}, line {i + 1}: {type(err).__name__} {err} (expected position_m (3), "
                             f"rotation_vector_rad (3), lengths_m ({m}), tensions_n ({m}), covariance 6x6 or null)") from None
        T.append(Tk)
        L.append(Lk)
        F.append(Fk)
        t = d.get("temperature_c")
        temp.append(np.nan if t is None else float(t))
        times.append(d.get("time"))
    cov = np.array(cov)
    temp = np.array(temp)
    s = Samples(np.array(T), np.array(L), np.array(F), np.asarray(head["home_lengths_m"], float),
                pose_covariance=None if np.isnan(cov).any() else cov,
                temperature_c=None if np.isnan(temp).any() else temp)
    return s, times

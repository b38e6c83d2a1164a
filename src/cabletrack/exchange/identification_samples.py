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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import atomic_path

__all__ = ["KIND", "Samples", "read_samples", "write_samples"]

KIND = "cdpr-identify-samples"


@dataclass
class Samples:
    """Measured samples (n of them, m cables).

    T_W_R (n, 4, 4): measured poses; pose_covariance (n, 6, 6) over (rotation vector [rad],
    translation [m]) or None (``pose_sigma`` then: (rotation [rad], position [m]) per axis);
    lengths_m (n, m) [m]: rope paid out by the drums (commanded unstretched lengths); tensions_n
    (n, m) [N]: load cells at the attachments; temperature_c (n,) [degC] or None (the plant's
    reference temperature); home_lengths_m (m,) [m]: the lengths at homing (where the drum error is 0).
    """

    T_W_R: np.ndarray
    lengths_m: np.ndarray
    tensions_n: np.ndarray
    home_lengths_m: np.ndarray
    pose_covariance: np.ndarray | None = None
    temperature_c: np.ndarray | None = None
    pose_sigma: tuple = (1e-4, 3e-3)

    def __post_init__(self):
        self.T_W_R = np.asarray(self.T_W_R, float).reshape(-1, 4, 4)
        n = len(self.T_W_R)
        self.lengths_m = np.asarray(self.lengths_m, float)
        self.tensions_n = np.asarray(self.tensions_n, float)
        self.home_lengths_m = np.asarray(self.home_lengths_m, float)
        m = self.home_lengths_m.shape[0]
        for name, a, shape in (("lengths_m", self.lengths_m, (n, m)), ("tensions_n", self.tensions_n, (n, m))):
            if a.shape != shape:
                raise ValueError(f"samples' {name} must have shape {shape}, got {a.shape}")
        if self.pose_covariance is not None:
            self.pose_covariance = np.asarray(self.pose_covariance, float)
            if self.pose_covariance.shape != (n, 6, 6):
                raise ValueError(f"samples' pose_covariance must have shape {(n, 6, 6)}, got "
                                 f"{self.pose_covariance.shape}")
        if self.temperature_c is not None:
            self.temperature_c = np.broadcast_to(np.asarray(self.temperature_c, float), (n,)).copy()
        if not np.all(np.isfinite(self.tensions_n)) or np.any(self.tensions_n <= 0):
            raise ValueError("samples' tensions_n must be finite and > 0 (drop samples without load cells)")

    @property
    def n(self) -> int:
        return len(self.T_W_R)


def write_samples(path, samples, cables, times=None) -> Path:
    """Write a ``Samples`` (with its cable names (m,) and optional ISO times (n,)) to path."""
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
    (``Samples``, times (n,) list of str or None). ValueError names the line and key."""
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

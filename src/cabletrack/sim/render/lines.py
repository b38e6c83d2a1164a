"""Segments of the scene (cables, towers) in 3-D and in the image.
"""

from __future__ import annotations

import numpy as np

from cabletrack.camera import CameraModel

from .models import SceneModel


def tower_width(scene: SceneModel, tower) -> float:
    return scene.tower_width_m if scene.tower_width_m is not None else 0.05 * tower.height_m


def segment_distance(p0, p1, q0, q1):
    """Closest distance between segments p0-p1 (..., 3) and q0-q1 (..., 3), and the parameter on p."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.sum(d1 * d1, -1)
    e = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    b = np.sum(d1 * d2, -1)
    denom = a * e - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(denom > 1e-12, np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = (b * s + f) / e
        t = np.clip(t, 0, 1)
        s = np.clip((b * t - c) / a, 0, 1)
    cp = p0 + s[..., None] * d1
    cq = q0 + t[..., None] * d2
    return np.linalg.norm(cp - cq, axis=-1), s


def polyline(cam: CameraModel, a_W, b_W, n: int = 40):
    """Image polyline (m, 2) of the straight segment a-b in W (only the part in front of the camera)."""
    t = np.linspace(0, 1, n)[:, None]
    pts = a_W[None] * (1 - t) + b_W[None] * t
    uv, valid = cam.project(pts)
    return uv[valid], pts[valid]

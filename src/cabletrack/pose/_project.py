"""Projection of points through many cameras in one vectorised call (the pose solver's hot path).

``CameraModel.project`` handles one camera per call; a frame of 8 cameras would pay its per-call
overhead 8 times per solver iteration. For pinhole cameras (OpenCV's rational model, the same
equations as ``cabletrack.camera.models``, checked against it in tests/pose/test_project.py) the
parameters of all cameras are stacked and the points of all cameras are projected at once; other
models fall back to one ``CameraModel.project`` call per camera.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np


class BatchProjector:
    """Project points (n, 3) in W, each through its own camera ``ci`` (n,), with Jacobians.

    Parameters
    ----------
    cameras : sequence of ``cabletrack.camera.CameraModel``.
    """

    def __init__(self, cameras: Sequence):
        self.cameras = list(cameras)
        self.fast = all(c.model == "pinhole" for c in self.cameras)
        T = np.array([np.asarray(c.T_C_W, float) for c in self.cameras]).reshape(-1, 4, 4)
        self.R, self.t = T[:, :3, :3], T[:, :3, 3]
        self.centres = -np.einsum("cji,cj->ci", self.R, self.t)
        self.size = np.array([[c.width, c.height] for c in self.cameras], float).reshape(-1, 2)
        self._bound: dict = {}
        if self.fast:
            K = np.array([np.asarray(c.K, float) for c in self.cameras]).reshape(-1, 3, 3)
            self.A, self.c = K[:, :2, :2], K[:, :2, 2]
            k = np.zeros((len(self.cameras), 8))
            for i, c in enumerate(self.cameras):
                k[i, : c.dist.size] = c.dist
            self.k = k
            self.r2max = np.array([math.tan(min(c.theta_max, math.pi / 2 * (1 - 1e-9))) ** 2 for c in self.cameras])

    def _gather(self, ci):
        key = ci.tobytes()
        g = self._bound.get(key)
        if g is None:
            if len(self._bound) > 256:
                self._bound.clear()
            g = (self.R[ci], self.t[ci], self.k[ci].T.copy(), self.r2max[ci], self.A[ci], self.c[ci], self.size[ci])
            self._bound[key] = g
        return g

    def project(self, ci, p_W, jacobian: bool = False, within_image: bool = False):
        """uv (n, 2) [px] (NaN where invalid), valid (n,) [, J_point (n, 2, 3) [px/m]]."""
        ci = np.asarray(ci, int)
        p_W = np.asarray(p_W, float)
        if not self.fast:
            return self._loop(ci, p_W, jacobian, within_image)
        R, tt, kT, r2max, A, c, s = self._gather(ci)
        pC = np.einsum("nij,nj->ni", R, p_W) + tt
        X, Y, Z = pC[:, 0], pC[:, 1], pC[:, 2]
        front = np.isfinite(Z) & (Z > 0)
        Zs = np.where(front, Z, 1.0)
        x, y = np.where(front, X, 0.0) / Zs, np.where(front, Y, 0.0) / Zs
        r2 = x * x + y * y
        valid = front & (r2 <= r2max)
        k1, k2, p1, p2, k3, k4, k5, k6 = kT
        n = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        m = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        rad = n / m
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        u = A[:, 0, 0] * xd + A[:, 0, 1] * yd + c[:, 0]
        v = A[:, 1, 0] * xd + A[:, 1, 1] * yd + c[:, 1]
        uv = np.stack([u, v], axis=-1)
        if within_image:
            valid &= (u >= -0.5) & (u <= s[:, 0] - 0.5) & (v >= -0.5) & (v <= s[:, 1] - 0.5)
        uv[~valid] = np.nan
        if not jacobian:
            return uv, valid
        dn = k1 + r2 * (2 * k2 + 3 * r2 * k3)
        dm = k4 + r2 * (2 * k5 + 3 * r2 * k6)
        drad = (dn * m - n * dm) / (m * m)
        D = np.empty((len(x), 2, 2))
        D[:, 0, 0] = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        D[:, 0, 1] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        D[:, 1, 0] = D[:, 0, 1]
        D[:, 1, 1] = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        AD = A @ D                                                   # (n, 2, 2)
        P = np.zeros((len(x), 2, 3))
        P[:, 0, 0] = P[:, 1, 1] = 1 / Zs
        P[:, 0, 2] = -x / Zs
        P[:, 1, 2] = -y / Zs
        J = AD @ P @ R
        J[~valid] = np.nan
        return uv, valid, J

    def _loop(self, ci, p_W, jacobian, within_image):
        n = len(ci)
        uv = np.full((n, 2), np.nan)
        valid = np.zeros(n, bool)
        J = np.full((n, 2, 3), np.nan) if jacobian else None
        for c in np.unique(ci):
            idx = np.flatnonzero(ci == c)
            out = self.cameras[c].project(p_W[idx], jacobians=jacobian, within_image=within_image)
            uv[idx], valid[idx] = out[0], out[1]
            if jacobian:
                J[idx] = out[2]
        return (uv, valid, J) if jacobian else (uv, valid)


_CACHE: dict = {}


def projector_for(cameras: Sequence) -> BatchProjector:
    """A cached ``BatchProjector`` for this list of (immutable) camera objects."""
    key = tuple(id(c) for c in cameras)
    bp = _CACHE.get(key)
    if bp is None or any(a is not b for a, b in zip(bp.cameras, cameras)):
        if len(_CACHE) > 64:
            _CACHE.clear()
        bp = BatchProjector(cameras)
        _CACHE[key] = bp
    return bp

"""Compiled (numba) form of the pinhole projection with its Jacobian, for the pose hot paths.

``project_intrinsics`` (camera/models.py) stays the one definition of every camera model; this
module compiles the same formulas of its pinhole branch (OpenCV's radial-tangential distortion,
``_pinhole_core``, then ``A = K[:2, :2]``) point by point, so that the pose solver's
Levenberg-Marquardt loop and the cold start's hypothesis scoring run without a numpy call per
step. ``CameraSet.pinhole_arrays`` packs a set's parameters for it; tests/camera/test_kernels.py
checks it against ``CameraSet.project`` to rounding.

A camera's parameters, stacked over the set (c cameras): ``Rc`` (c, 3, 3), ``tc`` (c, 3) the
cameras' T_C_W; ``lin`` (c, 5) fx, fy, cx, cy, skew [px]; ``kd`` (c, 8) k1 k2 p1 p2 k3 k4 k5 k6;
``lim2`` (c,) the squared largest normalised radius of the valid field; ``size`` (c, 2) width,
height [px].
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, fastmath=False, nogil=True)
def project_point(Rc, tc, lin, kd, lim2, size, c, px, py, pz, within_image, J):
    """One point p_W (px, py, pz) [m] through camera ``c``: (u, v, valid); ``J`` (2, 3), when it
    has rows, receives d(uv)/d(p_W) [px/m] (not masked: the formula's value where not valid)."""
    X = Rc[c, 0, 0] * px + Rc[c, 0, 1] * py + Rc[c, 0, 2] * pz + tc[c, 0]
    Y = Rc[c, 1, 0] * px + Rc[c, 1, 1] * py + Rc[c, 1, 2] * pz + tc[c, 1]
    Z = Rc[c, 2, 0] * px + Rc[c, 2, 1] * py + Rc[c, 2, 2] * pz + tc[c, 2]
    zs = Z if abs(Z) >= 1e-12 else 1e-12
    x = X / zs
    y = Y / zs
    r2 = x * x + y * y
    valid = np.isfinite(X + Y + Z) and Z > 0 and r2 <= lim2[c]
    k1, k2, p1, p2, k3, k4, k5, k6 = kd[c, 0], kd[c, 1], kd[c, 2], kd[c, 3], kd[c, 4], kd[c, 5], kd[c, 6], kd[c, 7]
    n = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    m = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rad = n / m
    xy2 = 2 * x * y
    xd = x * rad + p1 * xy2 + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + p2 * xy2
    fx, fy, cx, cy, sk = lin[c, 0], lin[c, 1], lin[c, 2], lin[c, 3], lin[c, 4]
    u = fx * xd + sk * yd + cx
    v = fy * yd + cy
    if within_image:
        valid = valid and u >= -0.5 and u <= size[c, 0] - 0.5 and v >= -0.5 and v <= size[c, 1] - 0.5
    if J.shape[0] == 2:
        dn = k1 + r2 * (2 * k2 + 3 * r2 * k3)
        dm = k4 + r2 * (2 * k5 + 3 * r2 * k6)
        drad = (dn * m - n * dm) / (m * m)
        off = xy2 * drad + 2 * p1 * x + 2 * p2 * y
        iz = 1.0 / zs
        a = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        d = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        # d(x', y')/d(p_C), then A = [[fx, sk], [0, fy]], then R_C_W
        j00, j01, j02 = a * iz, off * iz, -(a * x + off * y) * iz
        j10, j11, j12 = off * iz, d * iz, -(off * x + d * y) * iz
        c00, c01, c02 = fx * j00 + sk * j10, fx * j01 + sk * j11, fx * j02 + sk * j12
        c10, c11, c12 = fy * j10, fy * j11, fy * j12
        for k in range(3):
            J[0, k] = c00 * Rc[c, 0, k] + c01 * Rc[c, 1, k] + c02 * Rc[c, 2, k]
            J[1, k] = c10 * Rc[c, 0, k] + c11 * Rc[c, 1, k] + c12 * Rc[c, 2, k]
    return u, v, valid


@nb.njit(cache=True, nogil=True)
def project_points(Rc, tc, lin, kd, lim2, size, ci, pW, within_image, jacobian):
    """Points p_W (n, 3) through their cameras ci (n,): uv (n, 2) [px] (NaN where not valid),
    valid (n,), J (n, 2, 3) [px/m] (NaN where not valid; shape (0, 2, 3) without ``jacobian``)."""
    n = pW.shape[0]
    uv = np.empty((n, 2))
    valid = np.zeros(n, np.bool_)
    J = np.empty((n if jacobian else 0, 2, 3))
    dummy = np.empty((0, 3))
    for i in range(n):
        Ji = J[i] if jacobian else dummy
        u, v, ok = project_point(Rc, tc, lin, kd, lim2, size, ci[i], pW[i, 0], pW[i, 1], pW[i, 2], within_image, Ji)
        valid[i] = ok
        if ok:
            uv[i, 0], uv[i, 1] = u, v
        else:
            uv[i, 0] = uv[i, 1] = np.nan
            if jacobian:
                for a in range(2):
                    for b in range(3):
                        J[i, a, b] = np.nan
    return uv, valid, J

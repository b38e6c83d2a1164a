"""Compiled kernels of the cable robot (numba): the pulley-coupled catenary closures of the forward
kinematics, solved for all cables of all poses in one call.

``pulley_catenary_newton`` is fk.cable_state's Newton on (H, V_A) with the pulley coupled in (the
exit point and the wrapped length follow the tangent at the exit), step for step as the numpy
formulation did it (all cables advance together: one stopping test over all of them, one
backtracking loop), with the closed forms of catenary.catenary_spans_fast (Irvine 1981,
Eq. 2.32-2.33) written per cable instead of as array expressions.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _closure(H, VA, L, D, Dz, r, ea, w, out):
    """Residuals (rx, rz), the closure Jacobian d(rx, rz)/d(H, V_A) and the free length of one cable
    into out[0:7] = (rx, rz, J00, J01, J10, J11, free)."""
    TA = np.hypot(H, VA)
    d_h, d_z = H / TA, VA / TA
    beta = 0.5 * np.pi - np.arctan2(VA, H)
    q = 1.0 / (1.0 + TA / ea)
    free = max(L - r * beta * q, 1e-3)
    inv = 0.0 if np.isinf(ea) else 1.0 / ea
    VB = VA + w * free
    TAc = np.sqrt(H * H + VA * VA)
    TB = np.sqrt(H * H + VB * VB)
    a, b = VA / H, VB / H
    if a * b > 0:
        qq = (w * free / H) * (a + b) / (b * (TAc / H) + a * (TB / H))
        asd = np.arcsinh(qq)
        hd = H * H * (w * free) * (VB + VA) / ((VB * TAc + VA * TB) * TAc * TB)
    else:
        asd = np.arcsinh(b) - np.arcsinh(a)
        hd = VB / TB - VA / TAc
    dT_w = free * (VA + VB) / (TAc + TB)
    dx = H * free * inv + (H / w) * asd
    dz = (0.5 * w * free * free + VA * free) * inv + dT_w
    cross = -H * dT_w / (TAc * TB)
    J00 = free * inv + (asd - hd) / w
    J01 = cross
    J02 = H * inv + H / TB
    J10 = cross
    J11 = free * inv + hd / w
    J12 = (w * free + VA) * inv + VB / TB
    TA2 = TA ** 2
    TA3 = TA ** 3
    db0, db1 = VA / TA2, -H / TA2
    dq0, dq1 = -(q * q / ea) * d_h, -(q * q / ea) * d_z
    df0 = -r * (db0 * q + beta * dq0)
    df1 = -r * (db1 * q + beta * dq1)
    out[0] = dx - (D - r * (1.0 - d_z))
    out[1] = dz - (Dz - r * d_h)
    out[2] = J00 + J02 * df0 - r * (-H * VA / TA3)
    out[3] = J01 + J02 * df1 - r * (H * H / TA3)
    out[4] = J10 + J12 * df0 + r * (VA * VA / TA3)
    out[5] = J11 + J12 * df1 + r * (-H * VA / TA3)
    out[6] = free


@njit(cache=True, nogil=True)
def pulley_catenary_newton(H0, VA0, L, D, Dz, r, ea, w, scale):
    """Solve the pulley-coupled catenary closures of k cables (flat (k,) arrays, per-cable r, ea, w
    [m, N, N/m]) from (H0, VA0) [N]. Returns (k, 9): H, V_A, rx, rz [m], free [m], and the last Newton
    matrix's inverse entries G00, G01, G10, G11 (d(H, V_A)/d(span residuals))."""
    k = H0.shape[0]
    H, VA = H0.copy(), VA0.copy()
    cur = np.empty((k, 7))
    new = np.empty((k, 7))
    for j in range(k):
        _closure(H[j], VA[j], L[j], D[j], Dz[j], r[j], ea[j], w[j], cur[j])
    res = np.hypot(cur[:, 0], cur[:, 1])
    a_ = np.empty(k)
    b_ = np.empty(k)
    c_ = np.empty(k)
    d_ = np.empty(k)
    det = np.empty(k)
    dH = np.empty(k)
    dV = np.empty(k)
    s_ = np.empty(k)
    Hn = np.empty(k)
    Vn = np.empty(k)
    resn = np.empty(k)
    for _ in range(30):
        m = 0.0
        for j in range(k):
            a_[j], b_[j], c_[j], d_[j] = cur[j, 2], cur[j, 3], cur[j, 4], cur[j, 5]
            dj = a_[j] * d_[j] - b_[j] * c_[j]
            det[j] = dj if np.abs(dj) > 0 else 1e-300
            m = max(m, res[j] / scale[j])
        if m < 1e-14:
            break
        for j in range(k):
            rx, rz = cur[j, 0], cur[j, 1]
            dH[j] = -(d_[j] * rx - b_[j] * rz) / det[j]
            dV[j] = -(-c_[j] * rx + a_[j] * rz) / det[j]
            s_[j] = 0.9 * H[j] / max(-dH[j], 1e-300) if H[j] + dH[j] < 0.1 * H[j] else 1.0
        for _ in range(8):  # backtracking; the accepted trial is the next iterate
            anyw = False
            worse = np.zeros(k, np.bool_)
            for j in range(k):
                Hn[j], Vn[j] = H[j] + s_[j] * dH[j], VA[j] + s_[j] * dV[j]
                _closure(Hn[j], Vn[j], L[j], D[j], Dz[j], r[j], ea[j], w[j], new[j])
                resn[j] = np.hypot(new[j, 0], new[j, 1])
                worse[j] = resn[j] > res[j] * (1 - 1e-4 * s_[j]) + 1e-15 * scale[j]
                anyw |= worse[j]
            if not anyw:
                break
            for j in range(k):
                if worse[j]:
                    s_[j] = 0.5 * s_[j]
        H[:], VA[:], res[:] = Hn, Vn, resn
        cur[:] = new
    out = np.empty((k, 9))
    for j in range(k):
        out[j, 0], out[j, 1], out[j, 2], out[j, 3], out[j, 4] = H[j], VA[j], cur[j, 0], cur[j, 1], cur[j, 6]
        out[j, 5], out[j, 6], out[j, 7], out[j, 8] = (d_[j] / det[j], -b_[j] / det[j], -c_[j] / det[j],
                                                      a_[j] / det[j])
    return out

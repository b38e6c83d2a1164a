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


CABLE_FIELDS = 15  # columns of catenary_cable_forces' per-cable array (its docstring)


@njit(cache=True, nogil=True)
def _horizontal(B, exit_, out):
    """fk.horizontal_frame for one cable: out = (D, e_hx, e_hy); D [m] from the exit toward B."""
    dx, dy = B[0] - exit_[0], B[1] - exit_[1]
    D = np.sqrt(dx * dx + dy * dy)
    if D > 1e-12:
        out[0], out[1], out[2] = D, dx / D, dy / D
    else:
        out[0], out[1], out[2] = D, 1.0, 0.0


@njit(cache=True, nogil=True)
def catenary_cable_forces(B, L, H0, VA0, predict, D0, Dz0, G0, exits, r, ea, w):
    """fk.cable_state's catenary branch from a warm start, for n poses of m cables.

    B (n, m, 3) [m] attachments in W; L (n, m) [m] unstretched lengths; H0, VA0 (n, m) [N] the
    previous state; predict: move it first by the previous state's d(H, V_A)/d(D, Dz) G0 (n, m, 2, 2)
    from its spans D0, Dz0 (n, m) [m]; exits (m, 3) [m]; r, ea, w (m,) [m, N, N/m].
    Returns F (n, m, 3) [N] forces on the receiver, K (n, m, 3, 3) dF/dB [N/m], c (n, m, 15) per
    cable (H, V_A, V_B, T_A, T_B [N], free length [m], closure residual [m], D, Dz [m], d(H, V_A)/
    d(D, Dz) G00, G01, G10, G11, the exit tangent d_h, d_z) and e_h (n, m, 3).
    """
    n, m = L.shape
    Hf = np.empty(n * m)
    Vf = np.empty(n * m)
    Lf = np.empty(n * m)
    Df = np.empty(n * m)
    Dzf = np.empty(n * m)
    rf = np.empty(n * m)
    eaf = np.empty(n * m)
    wf = np.empty(n * m)
    sf = np.empty(n * m)
    eh = np.empty((n, m, 3))
    hz = np.empty(3)
    for i in range(n):
        for j in range(m):
            q = i * m + j
            _horizontal(B[i, j], exits[j], hz)
            D, Dz = hz[0], B[i, j, 2] - exits[j, 2]
            eh[i, j, 0], eh[i, j, 1], eh[i, j, 2] = hz[1], hz[2], 0.0
            H, VA = H0[i, j], VA0[i, j]
            if predict:  # first-order predictor from the previous state's Jacobian
                dD, dDz = D - D0[i, j], Dz - Dz0[i, j]
                Hp = H + G0[i, j, 0, 0] * dD + G0[i, j, 0, 1] * dDz
                VA = VA + G0[i, j, 1, 0] * dD + G0[i, j, 1, 1] * dDz
                H = Hp if Hp > 0.5 * H else 0.5 * H
            Hf[q], Vf[q], Lf[q], Df[q], Dzf[q] = H, VA, L[i, j], D, Dz
            rf[q], eaf[q], wf[q], sf[q] = r[j], ea[j], w[j], max(L[i, j], 1.0)
    sol = pulley_catenary_newton(Hf, Vf, Lf, Df, Dzf, rf, eaf, wf, sf)
    F = np.empty((n, m, 3))
    K = np.empty((n, m, 3, 3))
    c = np.empty((n, m, CABLE_FIELDS))
    for i in range(n):
        for j in range(m):
            q = i * m + j
            H, VA, rx, rz, free = sol[q, 0], sol[q, 1], sol[q, 2], sol[q, 3], sol[q, 4]
            G00, G01, G10, G11 = sol[q, 5], sol[q, 6], sol[q, 7], sol[q, 8]
            TA = np.hypot(H, VA)
            VB = VA + w[j] * free
            e0, e1 = eh[i, j, 0], eh[i, j, 1]
            F[i, j, 0], F[i, j, 1], F[i, j, 2] = -H * e0, -H * e1, -VB
            # K = -(e_h dH^T + (H / D)(P_h - e_h e_h^T) + e_z dV_B^T), dH = G00 e_h + G01 e_z, ...
            hd = H / max(Df[q], 1e-9)
            dH = (G00 * e0, G00 * e1, G01)
            dV = (G10 * e0, G10 * e1, G11)
            ev = (e0, e1, 0.0)
            for a in range(3):
                for b in range(3):
                    ph = (1.0 if a == b and a < 2 else 0.0) - ev[a] * ev[b]
                    K[i, j, a, b] = -(ev[a] * dH[b] + hd * ph + (1.0 if a == 2 else 0.0) * dV[b])
            c[i, j, 0], c[i, j, 1], c[i, j, 2], c[i, j, 3] = H, VA, VB, TA
            c[i, j, 4], c[i, j, 5], c[i, j, 6] = np.hypot(H, VB), free, np.hypot(rx, rz)
            c[i, j, 7], c[i, j, 8] = Df[q], Dzf[q]
            c[i, j, 9], c[i, j, 10], c[i, j, 11], c[i, j, 12] = G00, G01, G10, G11
            c[i, j, 13], c[i, j, 14] = H / TA, VA / TA
    return F, K, c, eh


@njit(cache=True, nogil=True)
def _skew(v, S):
    S[0, 0], S[0, 1], S[0, 2] = 0.0, -v[2], v[1]
    S[1, 0], S[1, 1], S[1, 2] = v[2], 0.0, -v[0]
    S[2, 0], S[2, 1], S[2, 2] = -v[1], v[0], 0.0


@njit(cache=True, nogil=True)
def _add_wrench(f, arm, g):
    """g (6,) += the wrench of force f (3,) [N] at arm (3,) [m] from the centre: (f, arm x f)."""
    g[0] += f[0]
    g[1] += f[1]
    g[2] += f[2]
    g[3] += arm[1] * f[2] - arm[2] * f[1]
    g[4] += arm[2] * f[0] - arm[0] * f[2]
    g[5] += arm[0] * f[1] - arm[1] * f[0]


@njit(cache=True, nogil=True)
def catenary_wrench(R, t, att, L, H0, VA0, predict, D0, Dz0, G0, exits, r, ea, w, w_fixed, load_f, load_a):
    """fk's evaluate for the catenary from a warm start: the cables at poses (R (n, 3, 3), t (n, 3))
    and the total wrench with its Jacobian.

    att (m, 3) [m] attachments in R; w_fixed (n, 6) [N, N m] the load that does not turn with the
    receiver; load_f (k, 3) [N] point loads in W at arms load_a (k, 3) [m] in R (weight, hoses).
    Returns g (n, 6) the wrench (cables + load; zero at equilibrium), J (n, 6, 6) dg/d(dr, dt) (left
    perturbation, as fk.wrench_jacobian), b (n, m, 3) the arms, and catenary_cable_forces' F, K, c, e_h.
    """
    n, m = L.shape
    B = np.empty((n, m, 3))
    b = np.empty((n, m, 3))
    for i in range(n):
        for j in range(m):
            for a in range(3):
                b[i, j, a] = R[i, a, 0] * att[j, 0] + R[i, a, 1] * att[j, 1] + R[i, a, 2] * att[j, 2]
                B[i, j, a] = b[i, j, a] + t[i, a]
    F, K, c, eh = catenary_cable_forces(B, L, H0, VA0, predict, D0, Dz0, G0, exits, r, ea, w)
    g = np.empty((n, 6))
    J = np.zeros((n, 6, 6))
    Sb = np.empty((3, 3))
    SF = np.empty((3, 3))
    KS = np.empty((3, 3))
    for i in range(n):
        g[i] = w_fixed[i]
        for j in range(m):
            f, bb = F[i, j], b[i, j]
            _add_wrench(f, bb, g[i])
            _skew(bb, Sb)
            _skew(f, SF)
            Kj = K[i, j]
            KS[:] = Kj @ Sb
            SK = Sb @ Kj
            J[i, :3, :3] -= KS
            J[i, :3, 3:] += Kj
            J[i, 3:, :3] += SF @ Sb - Sb @ KS
            J[i, 3:, 3:] += SK
        for k in range(load_f.shape[0]):
            arm = R[i] @ load_a[k]
            f = load_f[k]
            _add_wrench(f, arm, g[i])
            _skew(f, SF)
            _skew(arm, Sb)
            J[i, 3:, :3] += SF @ Sb
    return g, J, b, F, K, c, eh


@njit(cache=True, nogil=True)
def _spans_jac(H, VA, L0, ea, w, out):
    """catenary.catenary_spans_fast for one cable (H > 0, w > 0): out = (dx, dz, J00, J01, J02, J10,
    J11, J12), the spans [m] and d(dx, dz)/d(H, V_A, L0) (Irvine 1981, Eq. 2.32-2.33)."""
    inv = 0.0 if np.isinf(ea) else 1.0 / ea
    VB = VA + w * L0
    TA = np.sqrt(H * H + VA * VA)
    TB = np.sqrt(H * H + VB * VB)
    a, b = VA / H, VB / H
    if a * b > 0:
        asd = np.arcsinh((w * L0 / H) * (a + b) / (b * (TA / H) + a * (TB / H)))
        hd = H * H * (w * L0) * (VB + VA) / ((VB * TA + VA * TB) * TA * TB)
    else:
        asd = np.arcsinh(b) - np.arcsinh(a)
        hd = VB / TB - VA / TA
    dT_w = L0 * (VA + VB) / (TA + TB)
    out[0] = H * L0 * inv + (H / w) * asd
    out[1] = (0.5 * w * L0 * L0 + VA * L0) * inv + dT_w
    cross = -H * dT_w / (TA * TB)
    out[2] = L0 * inv + (asd - hd) / w
    out[3] = cross
    out[4] = H * inv + H / TB
    out[5] = cross
    out[6] = L0 * inv + hd / w
    out[7] = (w * L0 + VA) * inv + VB / TB


@njit(cache=True, nogil=True)
def _solve3(M, b, x):
    """x = M^-1 b for a 3 x 3 M by Gaussian elimination with partial pivoting (LAPACK's gesv, written
    out: the library call's overhead was most of the cost of so small a system). M is overwritten."""
    p = np.arange(3)
    y = b.copy()
    for j in range(3):
        k = j
        for i in range(j + 1, 3):
            if np.abs(M[i, j]) > np.abs(M[k, j]):
                k = i
        if k != j:
            for c in range(3):
                M[j, c], M[k, c] = M[k, c], M[j, c]
            y[j], y[k] = y[k], y[j]
        for i in range(j + 1, 3):
            f = M[i, j] / M[j, j]
            for c in range(j + 1, 3):
                M[i, c] -= f * M[j, c]
            y[i] -= f * y[j]
    for i in range(2, -1, -1):
        v = y[i]
        for c in range(i + 1, 3):
            v -= M[i, c] * x[c]
        x[i] = v / M[i, i]


@njit(cache=True, nogil=True)
def _closure_matrix(H, VB, TB, w, J, M):
    """The 3 x 3 Newton matrix d(dx, dz, T_B)/d(H, V_A, L0) of catenary_from_tension_b."""
    M[0, 0], M[0, 1], M[0, 2] = J[2], J[3], J[4]
    M[1, 0], M[1, 1], M[1, 2] = J[5], J[6], J[7]
    TBs = TB if TB > 0 else 1.0
    M[2, 0], M[2, 1], M[2, 2] = H / TBs, VB / TBs, w * VB / TBs


@njit(cache=True, nogil=True)
def catenary_from_tension(dx, dz, TBt, ea, w, init, H0, VA0, L00, tol, max_iterations, out):
    """catenary.catenary_from_tension_b for one cable (w > 0), element by element as the numpy
    version (Newton on (H, V_A, L0), then one polishing step). out = (H, V_A, L0, V_B, T_B,
    converged, iterations, closure residual [m])."""
    chord = np.hypot(dx, dz)
    inv = 0.0 if np.isinf(ea) else 1.0 / ea
    cs = chord if chord > 0 else 1.0
    if init:
        H, VA, L0 = H0, VA0, L00
    else:
        L0 = chord / (1 + TBt * inv)
        H = max(TBt * dx / cs, 1e-9 * TBt)
        VA = TBt * dz / cs - w * L0
    dxs = max(dx, 1e-12 * chord)
    J = np.empty(8)
    M = np.empty((3, 3))
    rv = np.empty(3)
    step = np.empty(3)
    it = 0
    polish = False
    VB = TB = 0.0
    for _ in range(max_iterations + 1):
        _spans_jac(H, VA, L0, ea, w, J)
        VB = VA + w * L0
        TB = np.hypot(H, VB)
        rv[0], rv[1], rv[2] = J[0] - dxs, J[1] - dz, TB - TBt
        if polish:
            break
        if max(np.hypot(rv[0], rv[1]) / chord, np.abs(rv[2]) / TBt) <= tol:
            polish = True  # one more plain Newton step takes the closures to rounding level
        _closure_matrix(H, VB, TB, w, J, M)
        _solve3(M, rv, step)
        step[:] = -step
        t = 1.0
        if H + step[0] < 0.1 * H:
            t = 0.9 * H / max(-step[0], 1e-300)
        if L0 + t * step[2] < 0.5 * L0:
            t = 0.5 * L0 / max(-step[2], 1e-300)
        H, VA, L0 = H + t * step[0], VA + t * step[1], L0 + t * step[2]
        it += 1
    res_m = np.hypot(J[0] - dxs, J[1] - dz)
    ok = (res_m <= 1e-10 * chord) and (np.abs(TB - TBt) <= 1e-8 * TBt) and (H > 0)
    out[0], out[1], out[2], out[3], out[4] = H, VA, L0, VB, TB
    out[5], out[6], out[7] = 1.0 if ok else 0.0, it, res_m


@njit(cache=True, nogil=True)
def catenary_from_tension_many(dx, dz, TBt, ea, w, init, H0, VA0, L00, tol, max_iterations):
    """catenary_from_tension over k cables (flat (k,) arrays). Returns (k, 8) as its out."""
    k = dx.shape[0]
    out = np.empty((k, 8))
    for q in range(k):
        catenary_from_tension(dx[q], dz[q], TBt[q], ea[q], w[q], init, H0[q], VA0[q], L00[q], tol,
                              max_iterations, out[q])
    return out


@njit(cache=True, nogil=True)
def _linearise(B, b, tangent, t, init, state, exits, r, ea, w, w_load, A, w_eff, tan):
    """One SQP linearisation of the IK (one pose, m cables): the spans from the pulley exits of the
    current tangents (m, 2), each cable's catenary with tension t (m,) [N] at B (m, 3) (arms b from the
    receiver's centre), its force f0 on the receiver and df = d(force)/d(T_B) at fixed ends (from the
    closure matrix at the solution); into A = [df; b x df] (6, m), w_eff = w_load + sum(f0 - t df,
    b x (f0 - t df)) (6,), the new tangents tan (m, 2) and state (m, 3) = (H, V_A, L0) (started from
    state where init). Returns the balance residual |sum(f0, b x f0) + w_load| [N, N m]."""
    m = t.shape[0]
    hz = np.empty(3)
    out = np.empty(8)
    J = np.empty(8)
    M = np.empty((3, 3))
    e3 = np.array([0.0, 0.0, 1.0])
    d = np.empty(3)
    g0 = w_load.copy()
    w_eff[:] = w_load
    for j in range(m):
        _horizontal(B[j], exits[j], hz)
        th, tz = tangent[j, 0], tangent[j, 1]
        dx = max(hz[0] - r[j] * (1.0 - tz), 0.0)  # geometry.spans
        dz = B[j, 2] - (exits[j, 2] + r[j] * th)
        catenary_from_tension(dx, dz, t[j], ea[j], w[j], init, state[j, 0], state[j, 1], state[j, 2],
                              1e-12, 60, out)
        H, VA, L0, VB, TB = out[0], out[1], out[2], out[3], out[4]
        state[j, 0], state[j, 1], state[j, 2] = H, VA, L0
        TA = np.hypot(H, VA)
        TAs = TA if TA > 0 else 1.0
        tan[j, 0], tan[j, 1] = H / TAs, VA / TAs
        _spans_jac(H, VA, L0, ea[j], w[j], J)
        _closure_matrix(H, VB, TB, w[j], J, M)
        _solve3(M, e3, d)  # d(H, V_A, L0)/dT_B
        dVB = d[1] + w[j] * d[2]
        e0, e1 = hz[1], hz[2]
        f = (-H * e0, -H * e1, -VB)
        df = (-d[0] * e0, -d[0] * e1, -dVB)
        bb = b[j]
        mdf = (bb[1] * df[2] - bb[2] * df[1], bb[2] * df[0] - bb[0] * df[2], bb[0] * df[1] - bb[1] * df[0])
        mf = (bb[1] * f[2] - bb[2] * f[1], bb[2] * f[0] - bb[0] * f[2], bb[0] * f[1] - bb[1] * f[0])
        for a in range(3):
            A[a, j], A[3 + a, j] = df[a], mdf[a]
            w_eff[a] += f[a] - t[j] * df[a]
            w_eff[3 + a] += mf[a] - t[j] * mdf[a]
            g0[a] += f[a]
            g0[3 + a] += mf[a]
    return np.sqrt(np.sum(g0 * g0))


@njit(cache=True, nogil=True)
def _chord_start(B, b, tangent, exits, r, A, tan):
    """The IK's first pass for one pose: unit chords from the pulley exits of the tangents (m, 2)
    into A = [u; b x u] (6, m), and the chords' own tangents into tan (m, 2)."""
    hz = np.empty(3)
    for j in range(B.shape[0]):
        _horizontal(B[j], exits[j], hz)
        th, tz = tangent[j, 0], tangent[j, 1]
        p = (exits[j, 0] + r[j] * (1.0 - tz) * hz[1], exits[j, 1] + r[j] * (1.0 - tz) * hz[2], exits[j, 2] + r[j] * th)
        c = (p[0] - B[j, 0], p[1] - B[j, 1], p[2] - B[j, 2])
        nc = np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        u = (c[0] / nc, c[1] / nc, c[2] / nc)
        bb = b[j]
        A[0, j], A[1, j], A[2, j] = u[0], u[1], u[2]
        A[3, j], A[4, j], A[5, j] = (bb[1] * u[2] - bb[2] * u[1], bb[2] * u[0] - bb[0] * u[2],
                                     bb[0] * u[1] - bb[1] * u[0])
        dx = max(hz[0] - r[j] * (1.0 - tz), 0.0)
        dz = B[j, 2] - p[2]
        hd = np.hypot(dx, dz)
        tan[j, 0], tan[j, 1] = dx / hd, dz / hd


@njit(cache=True, nogil=True)
def _distribute(A, w, lo, hi, tr, t):
    """statics.distribute_tensions (QP, 8 cables, unit weights) for one pose into t (m,); returns
    whether it is feasible (within the bounds to 1e-6 N, balanced to statics' tolerance)."""
    _qp_one(A, w, lo, hi, tr, t)
    res2 = 0.0
    wn2 = 0.0
    for a in range(6):
        v = w[a]
        for j in range(t.shape[0]):
            v += A[a, j] * t[j]
        res2 += v * v
        wn2 += w[a] * w[a]
    margin = np.inf
    for j in range(t.shape[0]):
        margin = min(margin, t[j] - lo[j], hi[j] - t[j])
    wscale = 1e-9 * (np.sqrt(wn2) + np.max(hi))
    return margin >= -1e-6 and np.sqrt(res2) <= max(wscale, 1e-6)


@njit(cache=True, nogil=True)
def ik_catenary_sqp(B, b, tangent, t, state, warm, exits, r, ea, w, w_load, lo, hi, t_ref, t_min, tol_n,
                    max_iterations):
    """ik._inverse_kinematics' fixed point for the elastic catenary, pose by pose (n poses of m cables,
    the same steps as the numpy loop it replaces): a straight-cable pass (unless warm), then SQP steps
    (linearise the cables' forces about the current tensions, distribute the tensions, move the
    tangents) until the balance residual is below 1e-8, the tensions changed by at most tol_n [N] and
    the tangents by at most 1e-11 m at the pulley. tangent (n, m, 2), t (n, m) [N] and state (n, m, 3)
    (H, V_A, L0) are the start (warm: the previous solution's) and are updated in place.
    Returns iterations (n,), the last distribution's feasibility (n,), settled (n,) (False: it did
    not settle in max_iterations) and its tensions (n, m) (for the report)."""
    n, m = t.shape
    its = np.zeros(n, np.int64)
    feasible = np.zeros(n, np.bool_)
    settled_out = np.zeros(n, np.bool_)
    td_t = np.zeros((n, m))
    A = np.empty((6, m))
    w_eff = np.empty(6)
    tan_now = np.empty((m, 2))
    t_new = np.empty(m)
    for i in range(n):
        last_change = np.inf
        for k in range(1 if warm else 0, max_iterations):
            settled = False
            if k > 0:
                res_now = _linearise(B[i], b[i], tangent[i], t[i], k > 1 or warm, state[i], exits, r, ea, w,
                                     w_load[i], A, w_eff, tan_now)
                settled = res_now < 1e-8 and last_change <= tol_n
            else:
                _chord_start(B[i], b[i], tangent[i], exits, r, A, tan_now)
                w_eff[:] = w_load[i]
            ok = _distribute(A, w_eff, lo[i], hi[i], t_ref[i], td_t[i])
            change = 0.0
            tchange = 0.0
            for j in range(m):
                t_new[j] = max(td_t[i, j], 1e-3 * t_min)
                change = max(change, np.abs(t_new[j] - t[i, j]))
                for a in range(2):
                    tchange = max(tchange, np.abs(tan_now[j, a] - tangent[i, j, a]) * r[j])
            if k == 0:
                change = np.inf
            settled = settled and tchange <= 1e-11
            if settled:  # a settled pose keeps the tensions whose catenaries were just checked in balance
                change = 0.0
            else:
                t[i] = t_new
                tangent[i] = tan_now
            last_change = change
            feasible[i] = ok
            its[i] += 1
            if k > 0 and (settled or (not ok and k >= 8)):  # infeasible after the catenaries settled: report it
                settled_out[i] = True
                break
    return its, feasible, settled_out, td_t


@njit(cache=True, nogil=True)
def _qp_one(A, w, lo, hi, tr, out):
    """statics._qp_polygon for a null space of dimension 2 (m = 8 cables on 6 DOF), one pose: the
    point of the feasible polygon nearest the origin, by the same enumeration of candidates in the
    same order (the origin, the projections on each edge's line, each pair's intersection).
    A (6, m), w (6,), lo, hi, tr (m,); into out (m,)."""
    r, m = A.shape
    k = m - r
    nc = 1 + 2 * m + m * (2 * m - 1)
    C = np.empty((nc, k))
    G = np.empty((2 * m, k))
    h = np.empty(2 * m)
    Ai = np.ascontiguousarray(A)
    U, S, Vt = np.linalg.svd(Ai)
    rhs = -w - Ai @ tr
    x = np.zeros(m)
    for q in range(r):
        if S[q] > 1e-12 * S[0]:
            cq = (U[:, q] @ rhs) / S[q]
            x += cq * Vt[q]
    t0 = tr + x
    N = Vt[r:].T.copy()  # (m, k)
    hmax = 0.0
    for j in range(m):
        G[j], G[m + j] = N[j], -N[j]
        h[j], h[m + j] = hi[j] - t0[j], t0[j] - lo[j]
    for j in range(2 * m):
        hmax = max(hmax, np.abs(h[j]))
    C[0] = 0.0
    for j in range(2 * m):
        gn = G[j, 0] * G[j, 0] + G[j, 1] * G[j, 1]
        s = h[j] / gn if gn > 1e-24 else 0.0
        C[1 + j, 0], C[1 + j, 1] = s * G[j, 0], s * G[j, 1]
    c = 1 + 2 * m
    for p in range(2 * m):
        for q in range(p + 1, 2 * m):
            det = G[p, 0] * G[q, 1] - G[p, 1] * G[q, 0]
            if np.abs(det) > 1e-12:
                C[c, 0] = (h[p] * G[q, 1] - h[q] * G[p, 1]) / det
                C[c, 1] = (G[p, 0] * h[q] - G[q, 0] * h[p]) / det
            else:
                C[c, 0], C[c, 1] = 1e30, 1e30
            c += 1
    scale = 1e-9 * (hmax + 1.0)
    best, best_cost, worst, worst_v = -1, np.inf, 0, np.inf
    for c in range(nc):
        v = -np.inf
        for j in range(2 * m):
            v = max(v, G[j, 0] * C[c, 0] + G[j, 1] * C[c, 1] - h[j])
        cost = C[c, 0] * C[c, 0] + C[c, 1] * C[c, 1]
        if v <= scale and cost < best_cost:
            best, best_cost = c, cost
        if np.isfinite(v) and v < worst_v:
            worst, worst_v = c, v
    idx = best if best >= 0 else worst  # infeasible: the least violation (the report names the cables)
    out[:] = t0 + N @ C[idx]


@njit(cache=True, nogil=True)
def qp_polygon2(A, w, lo, hi, tr):
    """_qp_one over n poses: A (n, 6, m), w (n, 6), lo, hi, tr (n, m). Returns t (n, m)."""
    out = np.empty(lo.shape)
    for i in range(A.shape[0]):
        _qp_one(A[i], w[i], lo[i], hi[i], tr[i], out[i])
    return out


@njit(cache=True, nogil=True)
def _R_from_rvec(v):
    """geometry.R_from_rvec's batch formula (Rodrigues, the series below 1e-6 rad) for one vector."""
    th = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    K = np.empty((3, 3))
    _skew(v, K)
    if th < 1e-6:
        a, b = 1.0 - th ** 2 / 6, 0.5 - th ** 2 / 24
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th ** 2
    return np.eye(3) + a * K + b * (K @ K)


@njit(cache=True, nogil=True)
def _residual_norms(g):
    n = g.shape[0]
    f = np.empty(n)
    mo = np.empty(n)
    for i in range(n):
        f[i] = np.sqrt(g[i, 0] ** 2 + g[i, 1] ** 2 + g[i, 2] ** 2)
        mo[i] = np.sqrt(g[i, 3] ** 2 + g[i, 4] ** 2 + g[i, 5] ** 2)
    return f, mo


@njit(cache=True, nogil=True)
def _warm(c):
    """The next evaluation's warm start (H, V_A, D, Dz, G) from catenary_cable_forces' columns."""
    n, m = c.shape[0], c.shape[1]
    G = np.empty((n, m, 2, 2))
    for i in range(n):
        for j in range(m):
            G[i, j, 0, 0], G[i, j, 0, 1], G[i, j, 1, 0], G[i, j, 1, 1] = c[i, j, 9], c[i, j, 10], c[i, j, 11], c[i, j, 12]
    return (np.ascontiguousarray(c[:, :, 0]), np.ascontiguousarray(c[:, :, 1]), np.ascontiguousarray(c[:, :, 7]),
            np.ascontiguousarray(c[:, :, 8]), G)


@njit(cache=True, nogil=True)
def fk_catenary_newton(R, t, g, J, c, att, L, exits, r, ea, w, w_fixed, load_f, load_a, tol_n, max_iterations):
    """fk._forward_kinematics' Newton for the catenary, all n poses together as the numpy loop does it
    (one evaluation of all poses per trial, done poses held): from poses R (n, 3, 3), t (n, 3) with
    their wrench g (n, 6), Jacobian J (n, 6, 6) and cable columns c (n, m, 15) (catenary_cable_forces),
    steps dx = -J^-1 g limited to 0.2 rad / 0.5 m, backtracking on |g_F| + |g_M| (10 halvings, down
    to 1e-3), until both residuals are below tol_n [N, N m] or no step helps at the rounding floor.
    Returns R, t, g, J, c at the end, iterations (n,), whether any step was taken, the residuals
    |g_F|, |g_M| (n,) and the stiffness's smallest eigenvalue (n,) (symmetric part of -dg/dx with rows
    (moment, force): positive at a stable equilibrium)."""
    n = L.shape[0]
    it = np.zeros(n, np.int64)
    stopped = np.zeros(n, np.bool_)
    done = np.zeros(n, np.bool_)
    stepped = False
    dxi = np.zeros((n, 6))
    s = np.empty(n)
    Rn = np.empty((n, 3, 3))
    tn = np.empty((n, 3))
    for _ in range(max_iterations):
        f, mo = _residual_norms(g)
        rr = f + mo
        alldone = True
        for i in range(n):
            done[i] = stopped[i] or (f[i] < tol_n and mo[i] < tol_n)
            alldone &= done[i]
        if alldone:
            break
        stepped = True
        singular = False
        for i in range(n):
            try:
                dxi[i] = -np.linalg.solve(J[i], g[i])
            except Exception:  # noqa: BLE001 (numba: LinAlgError)
                singular = True
        if singular:  # as numpy's batch: the pseudo-inverse for all poses
            for i in range(n):
                dxi[i] = -(np.linalg.pinv(J[i]) @ g[i])
        for i in range(n):
            if done[i]:
                dxi[i] = 0.0
            nr = np.sqrt(dxi[i, 0] ** 2 + dxi[i, 1] ** 2 + dxi[i, 2] ** 2)
            nt = np.sqrt(dxi[i, 3] ** 2 + dxi[i, 4] ** 2 + dxi[i, 5] ** 2)
            s[i] = min(1.0, min(0.2 / (nr + 1e-300), 0.5 / (nt + 1e-300)))
        H0, VA0, D0, Dz0, G0 = _warm(c)
        for _ in range(10):
            for i in range(n):
                Rn[i] = _R_from_rvec(s[i] * dxi[i, :3]) @ R[i]
                tn[i] = t[i] + s[i] * dxi[i, 3:]
            gn, Jn, bn, Fn, Kn, cn, ehn = catenary_wrench(Rn, tn, att, L, H0, VA0, True, D0, Dz0, G0, exits, r, ea,
                                                          w, w_fixed, load_f, load_a)
            fn, mn = _residual_norms(gn)
            anyw = False
            for i in range(n):
                if fn[i] + mn[i] > rr[i] and not done[i] and s[i] > 1e-3:
                    s[i] *= 0.5
                    anyw = True
            if not anyw:
                break
        for i in range(n):
            # at the rounding floor no step helps: stop there
            stopped[i] |= (fn[i] + mn[i] >= rr[i]) and (rr[i] < 10 * tol_n)
            if not done[i]:
                it[i] += 1
        R, t, g, J, c = Rn.copy(), tn.copy(), gn, Jn, cn
    f, mo = _residual_norms(g)
    eig = np.empty(n)
    K = np.empty((6, 6))
    for i in range(n):
        K[:3], K[3:] = -J[i, 3:], -J[i, :3]
        eig[i] = np.linalg.eigvalsh(0.5 * (K + K.T))[0]
    return R, t, g, J, c, it, stepped, f, mo, eig


@njit(cache=True, nogil=True)
def fk_catenary_solve(R, t, att, L, H0, VA0, predict, D0, Dz0, G0, exits, r, ea, w, w_fixed, load_f, load_a,
                      tol_n, max_iterations):
    """catenary_wrench at the prior poses from the cables' warm start, then fk_catenary_newton."""
    g, J, b, F, K, c, eh = catenary_wrench(R, t, att, L, H0, VA0, predict, D0, Dz0, G0, exits, r, ea, w, w_fixed,
                                           load_f, load_a)
    return fk_catenary_newton(R, t, g, J, c, att, L, exits, r, ea, w, w_fixed, load_f, load_a, tol_n,
                              max_iterations)


@njit(cache=True, nogil=True)
def tension_derivatives(H, VA, L0, ea, w):
    """d(H, V_A, L0)/dT_B (k, 3) of k catenaries (flat (k,) arrays, w > 0) with both ends fixed: the
    closure matrix d(dx, dz, T_B)/d(H, V_A, L0) at the solution, inverted on e_3."""
    k = H.shape[0]
    out = np.empty((k, 3))
    J = np.empty(8)
    M = np.empty((3, 3))
    e3 = np.array([0.0, 0.0, 1.0])
    for q in range(k):
        _spans_jac(H[q], VA[q], L0[q], ea[q], w[q], J)
        VB = VA[q] + w[q] * L0[q]
        _closure_matrix(H[q], VB, np.hypot(H[q], VB), w[q], J, M)
        _solve3(M, e3, out[q])
    return out


@njit(cache=True, nogil=True)
def ik_catenary_final(B, b, tangent, t, state, exits, r, ea, w, w_load):
    """The IK's result after its fixed point (n poses of m cables): geometry.spans at the final tangents
    (n, m, 2), each catenary with tension t (n, m) [N] at B from state (n, m, 3) (H, V_A, L0) as
    catenary_from_tension_b(..., initial=state), the cable forces on the receiver and the balance
    residual. Returns dx, dz, beta (n, m), p, e_h (n, m, 3), cat (n, m, 8) (catenary_from_tension's
    out), F (n, m, 3) [N] and |sum(F, b x F) + w_load| (n,) [N, N m]."""
    n, m = t.shape
    dxa, dza, beta = np.empty((n, m)), np.empty((n, m)), np.empty((n, m))
    p, eh, F = np.empty((n, m, 3)), np.empty((n, m, 3)), np.empty((n, m, 3))
    cat = np.empty((n, m, 8))
    res = np.empty(n)
    hz = np.empty(3)
    g = np.empty(6)
    for i in range(n):
        g[:] = w_load[i]
        for j in range(m):
            _horizontal(B[i, j], exits[j], hz)
            th, tz = tangent[i, j, 0], tangent[i, j, 1]
            eh[i, j, 0], eh[i, j, 1], eh[i, j, 2] = hz[1], hz[2], 0.0
            p[i, j, 0] = exits[j, 0] + r[j] * (1.0 - tz) * hz[1]
            p[i, j, 1] = exits[j, 1] + r[j] * (1.0 - tz) * hz[2]
            p[i, j, 2] = exits[j, 2] + r[j] * th
            beta[i, j] = 0.5 * np.pi - np.arctan2(tz, th)
            dxa[i, j] = max(hz[0] - r[j] * (1.0 - tz), 0.0)
            dza[i, j] = B[i, j, 2] - p[i, j, 2]
            catenary_from_tension(dxa[i, j], dza[i, j], t[i, j], ea[j], w[j], True, state[i, j, 0], state[i, j, 1],
                                  state[i, j, 2], 1e-12, 60, cat[i, j])
            H, VB = cat[i, j, 0], cat[i, j, 3]
            f = (-H * hz[1], -H * hz[2], -VB)
            F[i, j, 0], F[i, j, 1], F[i, j, 2] = f[0], f[1], f[2]
            _add_wrench(F[i, j], b[i, j], g)
        res[i] = np.sqrt(np.sum(g * g))
    return dxa, dza, beta, p, eh, cat, F, res

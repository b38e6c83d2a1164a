"""Cable models: straight inextensible, straight elastic and the elastic catenary (Irvine).

One cable runs from end A (at the origin of its vertical plane) to end B at horizontal distance
``dx >= 0`` and height ``dz`` (negative when B is below A). The Lagrangian coordinate ``s`` runs
along the *unstretched* cable from A (s = 0) to B (s = L0). The cable's tension vector, in the
direction of increasing s, has the constant horizontal component ``H`` and the vertical
component ``V(s) = V_A + w s`` (w: weight per unstretched length [N/m]), so that
``V_B = V_A + w L0``. The cable pulls support A with the force ``(H, V_A)`` and support B with
``(-H, -V_B)`` (plane coordinates: horizontal toward B, vertical up).

Irvine's closed form (Irvine 1981, Eq. 2.32-2.33; Gambhir 2004, Eq. 4.36) gives the spans:

    dx = H L0 / EA + (H / w) [asinh(V_B / H) - asinh(V_A / H)]
    dz = w L0^2 / (2 EA) + V_A L0 / EA + (T_B - T_A) / w,      T = sqrt(H^2 + V^2)

``elastic_catenary`` solves these two closure equations for ``(H, V_A)`` by Newton's method
with the analytic Jacobian (``catenary_spans(..., jacobian=True)``), started from the exact
inextensible catenary (or the straight elastic cable when the cable must stretch to reach).
The differences of asinh and of T are evaluated in cancellation-free forms, so that w -> 0 and
EA -> inf are reached smoothly.

References
----------
[1] H. M. Irvine, "Cable Structures", MIT Press, Cambridge MA, 1981, ch. 2.
[2] M. Gambhir, "Stability Analysis and Design of Structures", Springer, 2004 (elastic catenary).
[3] W. O'Brien, "General solution of suspended cable problems", J. Struct. Div. ASCE 93 (1967).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _kernels as _k

G0 = 9.80665  # standard gravity [m/s^2]


def _asinh_diff(a, b, diff=None):
    """asinh(b) - asinh(a), without cancellation when a and b have the same sign (diff = b - a)."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    diff = b - a if diff is None else diff
    sa, sb = np.sqrt(1 + a * a), np.sqrt(1 + b * b)
    same = a * b > 0
    den = np.where(same, b * sa + a * sb, 1.0)
    q = np.where(same, diff * (b + a) / np.where(den == 0, 1.0, den), 0.0)
    return np.where(same, np.arcsinh(q), np.arcsinh(b) - np.arcsinh(a))


def _tension_terms(H, VA, L0, w):
    """(T_A, T_B, (T_B - T_A)/w, (H/w)(asinh(V_B/H) - asinh(V_A/H))) without 0/0 at w -> 0."""
    VB = VA + w * L0
    TA = np.hypot(H, VA)
    TB = np.hypot(H, VB)
    # (T_B - T_A) / w = L0 (V_A + V_B) / (T_A + T_B)   (exact identity)
    dT_w = L0 * (VA + VB) / np.where(TA + TB > 0, TA + TB, 1.0)
    Hs = np.where(H > 0, H, 1.0)
    a, b = VA / Hs, VB / Hs
    # (H/w) asinh-difference; for w = 0 it is H L0 / T.
    wpos = w > 0
    ws = np.where(wpos, w, 1.0)
    xa = np.where(wpos, (H / ws) * _asinh_diff(a, b, w * L0 / Hs), H * L0 / np.where(TA > 0, TA, 1.0))
    xa = np.where(H > 0, xa, 0.0)
    return TA, TB, VB, dT_w, xa


def catenary_spans(horizontal_force, vertical_force_a, unstretched_length, ea, weight_per_length,
                   *, jacobian: bool = False):
    """Spans of an elastic catenary for given end forces (the inverse form the IK needs).

    Parameters
    ----------
    horizontal_force : (...,) [N]  H >= 0, the horizontal component of the tension.
    vertical_force_a : (...,) [N]  V_A, vertical component of the tension at A (positive up).
    unstretched_length : (...,) [m]  L0 > 0.
    ea : (...,) [N]  axial stiffness E*A (np.inf for an inextensible cable).
    weight_per_length : (...,) [N/m]  w >= 0, weight per unstretched length.
    jacobian : also return d(dx, dz)/d(H, V_A, L0), shape (..., 2, 3) [m/N, m/N, 1].

    Returns
    -------
    dx, dz : (...,) [m] horizontal and vertical span from A to B (Irvine 1981, Eq. 2.32-2.33);
    and the Jacobian when asked.
    """
    H, VA, L0, ea, w = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                                              (horizontal_force, vertical_force_a, unstretched_length,
                                               ea, weight_per_length)))
    inv_ea = np.where(np.isinf(ea), 0.0, 1.0 / ea)
    TA, TB, VB, dT_w, xa = _tension_terms(H, VA, L0, w)
    dx = H * L0 * inv_ea + xa
    dz = (0.5 * w * L0 * L0 + VA * L0) * inv_ea + dT_w
    if not jacobian:
        return dx, dz
    J = np.empty(H.shape + (2, 3))
    TAs, TBs = np.where(TA > 0, TA, 1.0), np.where(TB > 0, TB, 1.0)
    # (H/w)(1/T_B - 1/T_A) = -H L0 (V_A+V_B) / ((T_A+T_B) T_A T_B), no cancellation
    cross = -H * dT_w / (TAs * TBs)
    # d/dH of the asinh term: (1/w)[asinh(b)-asinh(a) - V_B/T_B + V_A/T_A]
    Hs = np.where(H > 0, H, 1.0)
    wpos = w > 0
    ws = np.where(wpos, w, 1.0)
    a, b = VA / Hs, VB / Hs
    g = _asinh_diff(a, b, w * L0 / Hs) - (VB / TBs - VA / TAs)
    # small-w limit: g ~ (b - a) m^2/(1+m^2)^1.5 with m the mid slope; (b-a)/w = L0/H
    m = 0.5 * (a + b)
    g_small = (L0 / Hs) * m * m / (1 + m * m) ** 1.5
    small = (~wpos) | (np.abs(b - a) < 1e-6)
    dxdH = L0 * inv_ea + np.where(small, g_small, g / ws)
    # d/dV_A (V_B/T_B - V_A/T_A)/w  -> uses h(V) = V/T, written without cancellation
    same = VA * VB > 0
    den = VB * TAs + VA * TBs
    hd = np.where(same, H * H * (w * L0) * (VB + VA) / np.where(den == 0, 1.0, den),
                  VB * TAs - VA * TBs) / (TAs * TBs)  # = V_B/T_B - V_A/T_A
    hd_small = L0 * H * H / np.hypot(H, 0.5 * (VA + VB)) ** 3
    dzdV = L0 * inv_ea + np.where((~wpos) | (np.abs(VB - VA) < 1e-9 * (np.abs(VA) + H + 1e-300)),
                                  hd_small, hd / ws)
    J[..., 0, 0] = dxdH
    J[..., 0, 1] = cross
    J[..., 0, 2] = H * inv_ea + H / TBs
    J[..., 1, 0] = cross
    J[..., 1, 1] = dzdV
    J[..., 1, 2] = (w * L0 + VA) * inv_ea + VB / TBs
    return dx, dz, J


def catenary_spans_fast(H, VA, L0, ea: float, w: float):
    """``catenary_spans(..., jacobian=True)`` for the hot path: H > 0, w > 0; ea and w scalars or
    arrays broadcasting against H (e.g. (m,) per cable).

    Same closed forms with fewer temporaries (the forward kinematics calls it every step).
    Returns dx, dz (...,) [m] and J (..., 2, 3).
    """
    if np.ndim(ea) == 0:
        inv = 0.0 if np.isinf(ea) else 1.0 / ea
    else:
        ea = np.asarray(ea, dtype=float)
        inv = np.where(np.isinf(ea), 0.0, 1.0 / ea)
    VB = VA + w * L0
    TA = np.sqrt(H * H + VA * VA)
    TB = np.sqrt(H * H + VB * VB)
    a, b = VA / H, VB / H
    same = a * b > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        q = (w * L0 / H) * (a + b) / (b * (TA / H) + a * (TB / H))
    asd = np.where(same, np.arcsinh(np.where(same, q, 0.0)), np.arcsinh(b) - np.arcsinh(a))
    dT_w = L0 * (VA + VB) / (TA + TB)
    dx = H * L0 * inv + (H / w) * asd
    dz = (0.5 * w * L0 * L0 + VA * L0) * inv + dT_w
    with np.errstate(invalid="ignore", divide="ignore"):
        hd_same = H * H * (w * L0) * (VB + VA) / ((VB * TA + VA * TB) * TA * TB)
    hd = np.where(same, hd_same, VB / TB - VA / TA)
    J = np.empty(np.shape(H) + (2, 3))
    cross = -H * dT_w / (TA * TB)
    J[..., 0, 0] = L0 * inv + (asd - hd) / w
    J[..., 0, 1] = cross
    J[..., 0, 2] = H * inv + H / TB
    J[..., 1, 0] = cross
    J[..., 1, 1] = L0 * inv + hd / w
    J[..., 1, 2] = (w * L0 + VA) * inv + VB / TB
    return dx, dz, J


@dataclass
class CatenaryResult:
    """Solution of one or many elastic catenaries (arrays broadcast over the inputs).

    Attributes (all (...,) arrays)
    ------------------------------
    horizontal_force [N]: H, the constant horizontal component of the tension.
    vertical_force_a, vertical_force_b [N]: V_A and V_B = V_A + w L0, vertical components of the
        tension at A and B (positive up). The cable pulls A with (H, V_A) and B with (-H, -V_B).
    tension_a, tension_b [N]: sqrt(H^2 + V^2) at both ends.
    converged: closure residual below tolerance. slack: the cable cannot pull (w = 0 and the
        chord is not longer than L0: a straight cable would have to push); forces are then 0.
    iterations, residual_m: Newton iterations and final closure residual [m].
    """

    dx: np.ndarray
    dz: np.ndarray
    unstretched_length: np.ndarray
    ea: np.ndarray
    weight_per_length: np.ndarray
    horizontal_force: np.ndarray
    vertical_force_a: np.ndarray
    vertical_force_b: np.ndarray
    tension_a: np.ndarray
    tension_b: np.ndarray
    converged: np.ndarray
    slack: np.ndarray
    iterations: np.ndarray
    residual_m: np.ndarray
    reason: np.ndarray = field(default=None)

    @property
    def tangent_a(self) -> np.ndarray:
        """(..., 2) unit tangent (horizontal, vertical) at A, pointing toward B along the cable."""
        return _unit2(self.horizontal_force, self.vertical_force_a)

    @property
    def tangent_b(self) -> np.ndarray:
        """(..., 2) unit tangent at B, pointing away from A (continuing the cable)."""
        return _unit2(self.horizontal_force, self.vertical_force_b)

    @property
    def weight(self) -> np.ndarray:
        """Cable weight w L0 [N]."""
        return self.weight_per_length * self.unstretched_length

    def shape(self, n: int = 50) -> np.ndarray:
        """Points along the cable, (..., n, 2) [m] in the cable plane (horizontal from A, height).

        Lagrangian form of Irvine's solution at s = L0 * k / (n - 1):
        x(s) = H s / EA + (H/w)[asinh(V(s)/H) - asinh(V_A/H)],
        z(s) = (V_A s + w s^2 / 2) / EA + (T(s) - T_A) / w.
        """
        if n < 2:
            raise ValueError(f"n must be at least 2, got {n}")
        s = self.unstretched_length[..., None] * np.linspace(0.0, 1.0, n)
        H = self.horizontal_force[..., None]
        VA = self.vertical_force_a[..., None]
        x, z = catenary_spans(H, VA, np.maximum(s, 1e-300), self.ea[..., None],
                              self.weight_per_length[..., None])
        x = np.where(s > 0, x, 0.0)
        z = np.where(s > 0, z, 0.0)
        return np.stack([x, z], axis=-1)

    def sag(self, n: int = 201) -> np.ndarray:
        """Largest distance of the cable below its chord, measured vertically (...,) [m]."""
        p = self.shape(n)
        dx = self.dx[..., None]
        chord_z = np.where(dx > 0, p[..., 0] / np.where(dx > 0, dx, 1.0), np.linspace(0, 1, n)) * self.dz[..., None]
        return np.max(chord_z - p[..., 1], axis=-1)


def _unit2(h, v):
    n = np.hypot(h, v)
    n = np.where(n > 0, n, 1.0)
    return np.stack([h / n, v / n], axis=-1)


def _initial_guess(dx, dz, L0, ea, w):
    """Start for Newton: exact inextensible catenary when L0 > chord, else the straight elastic cable."""
    chord = np.hypot(dx, dz)
    inv_ea = np.where(np.isinf(ea), 0.0, 1.0 / ea)
    # straight elastic cable reaching the chord (at least a little tension)
    T_el = np.where(inv_ea > 0, (chord / L0 - 1.0) / np.where(inv_ea > 0, inv_ea, 1.0), 0.0)
    T_el = np.maximum(T_el, 0.05 * w * L0 + 1e-6)
    cosine = np.where(chord > 0, dx / np.where(chord > 0, chord, 1.0), 0.0)
    H_el = np.maximum(T_el * cosine, 1e-9 * (T_el + w * L0))
    VA_el = T_el * np.where(chord > 0, dz / np.where(chord > 0, chord, 1.0), -1.0) - 0.5 * w * L0
    # inextensible catenary: sqrt(L0^2 - dz^2) = 2 a sinh(dx / 2a), a = H / w
    r2 = (L0 * L0 - dz * dz) / np.where(dx > 0, dx * dx, 1.0)
    hanging = (w > 0) & (dx > 0) & (r2 > 1.0 + 1e-10) & (L0 + dz > 0)
    r = np.sqrt(np.where(hanging, r2, 4.0))
    # solve sinh(xi)/xi = r for xi > 0 by Newton on f = log(sinh xi / xi) - log r
    xi = np.where(r < 3.0, np.sqrt(6.0 * (r - 1.0)), np.log(2 * r) + np.log(np.log(2 * r) + 1.0))
    logr = np.log(r)
    for _ in range(30):
        f = np.log(np.sinh(xi) / xi) - logr
        if np.max(np.abs(f)) < 1e-15:
            break
        fp = 1.0 / np.tanh(xi) - 1.0 / xi
        xi = np.maximum(xi - f / fp, 1e-8)
    a = np.where(hanging, dx, 1.0) / (2 * xi)
    delta = 2 * xi
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        u = np.log(np.where(hanging, (L0 + dz) / (a * np.expm1(delta)), 1.0))
    H_c = w * a
    VA_c = H_c * np.sinh(u)
    H0 = np.where(hanging, H_c, H_el)
    VA0 = np.where(hanging, VA_c, VA_el)
    return H0, VA0


def elastic_catenary(dx, dz, unstretched_length, ea, weight_per_length, *, tol: float = 1e-12,
                     max_iterations: int = 60, initial=None) -> CatenaryResult:
    """Solve the elastic catenary between A = (0, 0) and B = (dx, dz) (Irvine 1981, ch. 2).

    Parameters
    ----------
    dx : (...,) [m] horizontal span, >= 0 (0: a vertical cable).
    dz : (...,) [m] height of B above A (negative when B is below A).
    unstretched_length : (...,) [m] L0 > 0.
    ea : (...,) [N] axial stiffness E*A > 0 (np.inf: inextensible).
    weight_per_length : (...,) [N/m] w >= 0 (0: weightless, a straight elastic cable).
    tol : closure tolerance relative to L0 [1].
    initial : optional (H, V_A) start [N] (a nearby previous solution).

    Returns
    -------
    CatenaryResult. Elementwise: ``converged`` False with a ``reason`` when no solution was
    found; ``slack`` True when a weightless cable is not longer than... i.e. would have to push
    (forces 0). Never NaN for finite input.
    """
    dx, dz, L0, ea, w = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                                              (dx, dz, unstretched_length, ea, weight_per_length)))
    for name, v, ok in (("dx", dx, dx >= 0), ("unstretched_length", L0, L0 > 0), ("ea", ea, ea > 0),
                        ("weight_per_length", w, w >= 0)):
        if not np.all(ok & ~np.isnan(v)):
            raise ValueError(f"{name} must be {'>= 0' if name in ('dx', 'weight_per_length') else '> 0'}, "
                             f"got {v[~ok].ravel()[:3].tolist()}")
    shape = dx.shape
    inv_ea = np.where(np.isinf(ea), 0.0, 1.0 / ea)
    chord = np.hypot(dx, dz)
    # weightless cables are straight: closed form (slack if the chord is not longer than L0)
    weightless = w == 0
    if initial is not None:
        H, VA = (np.broadcast_to(np.asarray(x, float), shape).copy() for x in initial)
        bad = ~(np.isfinite(H) & np.isfinite(VA) & (H > 0))
        if np.any(bad):
            H0, VA0 = _initial_guess(dx, dz, L0, ea, w)
            H, VA = np.where(bad, H0, H), np.where(bad, VA0, VA)
    else:
        H, VA = _initial_guess(dx, dz, L0, ea, w)
    vertical = dx <= 1e-12 * L0
    scale = L0
    it = np.zeros(shape, dtype=int)
    active = ~weightless & ~vertical
    res = np.zeros(shape)
    for k in range(max_iterations):
        X, Z, J = catenary_spans(H, VA, L0, ea, w, jacobian=True)
        rx, rz = X - dx, Z - dz
        res = np.hypot(rx, rz)
        done = res <= tol * scale
        active = active & ~done
        if not np.any(active):
            break
        a, b, c, d = J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1]
        det = a * d - b * c
        det = np.where(np.abs(det) > 0, det, 1e-300)
        dH = -(d * rx - b * rz) / det
        dV = -(-c * rx + a * rz) / det
        # keep H positive: at most shrink it tenfold per step; limit the V step likewise
        t = np.ones(shape)
        shrink = H + dH < 0.1 * H
        t = np.where(shrink, 0.9 * H / np.where(dH != 0, -dH, 1.0), t)
        lim = 10 * (np.abs(VA) + H + w * L0)
        t = np.minimum(t, np.where(np.abs(dV) * t > lim, lim / np.where(dV != 0, np.abs(dV), 1.0), t))
        # backtrack while the residual grows
        for _ in range(8):
            Hn, Vn = H + t * dH, VA + t * dV
            Xn, Zn = catenary_spans(Hn, Vn, L0, ea, w)
            worse = np.hypot(Xn - dx, Zn - dz) > res * (1 - 1e-4 * t) + 1e-15 * scale
            worse &= active
            if not np.any(worse):
                break
            t = np.where(worse, 0.5 * t, t)
        H = np.where(active, Hn, H)
        VA = np.where(active, Vn, VA)
        it = it + active
    # one more plain Newton step polishes the converged ones to rounding level (the forces of a
    # stiff cable amplify a closure error of 1e-12 L0 to ~1e-5 N)
    X, Z, J = catenary_spans(H, VA, L0, ea, w, jacobian=True)
    rx, rz = X - dx, Z - dz
    a, b, c, d = J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1]
    det = a * d - b * c
    det = np.where(np.abs(det) > 0, det, 1e-300)
    Hn = H - (d * rx - b * rz) / det
    Vn = VA - (-c * rx + a * rz) / det
    Xn, Zn = catenary_spans(Hn, Vn, L0, ea, w)
    better = (np.hypot(Xn - dx, Zn - dz) < np.hypot(rx, rz)) & (Hn > 0) & ~weightless & ~vertical
    H, VA = np.where(better, Hn, H), np.where(better, Vn, VA)
    # closed forms for the special cases
    # weightless: straight elastic cable
    T_st = np.where(inv_ea > 0, np.maximum(chord / L0 - 1.0, 0.0) / np.where(inv_ea > 0, inv_ea, 1.0), 0.0)
    cs = np.where(chord > 0, chord, 1.0)
    slack = weightless & (chord <= L0)
    H = np.where(weightless, T_st * dx / cs, H)
    VA = np.where(weightless, T_st * dz / cs, VA)
    # vertical cable (dx = 0): H = 0, V from the z closure
    if np.any(vertical & ~weightless):
        # dz = +-[L0 + (V_A L0 + w L0^2/2)/EA]-like; hanging from the upper end: T(s) linear
        # z(L0) for H = 0 and V not changing sign: dz = sign(V) L0 + (V_A L0 + w L0^2 / 2) / EA
        # A above B (dz < 0): V < 0 along the cable; B above A: V > 0.
        sgn = np.where(dz < 0, -1.0, 1.0)
        VAv = np.where(inv_ea > 0, (dz - sgn * L0) / np.where(inv_ea > 0, L0 * inv_ea, 1.0) - 0.5 * w * L0,
                       np.nan)
        # the cable's weight keeps the lower part taut only if V keeps its sign
        VAv = np.where(sgn < 0, np.minimum(VAv, -w * L0), np.maximum(VAv, 0.0))
        VAv = np.where(np.isnan(VAv), np.where(sgn < 0, -w * L0, 0.0), VAv)
        sel = vertical & ~weightless
        H = np.where(sel, 0.0, H)
        VA = np.where(sel, VAv, VA)
    X, Z = catenary_spans(H, VA, L0, ea, w)
    res = np.where(slack, 0.0, np.hypot(X - dx, Z - dz))
    converged = res <= max(tol, 1e-12) * scale * 10 + 1e-12
    VB = VA + w * L0
    reason = np.where(converged, "", "closure not met: the cable cannot span the ends at this length")
    reason = np.where(slack, "slack: a weightless cable shorter than its length would have to push", reason)
    return CatenaryResult(dx=dx, dz=dz, unstretched_length=L0, ea=ea, weight_per_length=w,
                          horizontal_force=H, vertical_force_a=VA, vertical_force_b=VB,
                          tension_a=np.hypot(H, VA), tension_b=np.hypot(H, VB), converged=converged,
                          slack=slack, iterations=it, residual_m=res, reason=reason)


def catenary_from_tension_b(dx, dz, tension_b, ea, weight_per_length, *, initial=None, tol=1e-12,
                            max_iterations=60):
    """The elastic catenary between A and B with a given tension at B (used by the IK).

    Solves (H, V_A, L0) from the closures dx, dz and sqrt(H^2 + V_B^2) = tension_b.

    Parameters: dx, dz [m], tension_b [N] (> 0), ea [N], weight_per_length [N/m], all (...,).
    initial: optional (H, V_A, L0). Returns ``(CatenaryResult, info dict)``.
    """
    fast = bool(np.all(np.asarray(weight_per_length) > 0))
    if fast:
        return _catenary_from_tension_compiled(dx, dz, tension_b, ea, weight_per_length, initial, tol, max_iterations)
    scalar = np.ndim(ea) == 0 and np.ndim(weight_per_length) == 0
    ea_s, w_s = (float(ea), float(weight_per_length)) if scalar else (None, None)
    dx, dz, TBt, ea, w = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                                               (dx, dz, tension_b, ea, weight_per_length)))
    if not scalar:
        ea_s, w_s = ea, w
    shape = dx.shape
    chord = np.hypot(dx, dz)
    inv_ea = np.where(np.isinf(ea), 0.0, 1.0 / ea)
    cs = np.where(chord > 0, chord, 1.0)
    if initial is None:
        L0 = chord / (1 + TBt * inv_ea)
        VB = TBt * dz / cs
        H = np.maximum(TBt * dx / cs, 1e-9 * TBt)
        VA = VB - w * L0
    else:
        H, VA, L0 = (np.broadcast_to(np.asarray(x, float), shape).copy() for x in initial)
    dxs = np.maximum(dx, 1e-12 * chord)  # near-vertical cables: keep a positive span
    it = np.zeros(shape, dtype=int)
    active = np.ones(shape, bool)
    polish = False
    for _ in range(max_iterations + 1):
        if fast:
            X, Z, J = catenary_spans_fast(H, VA, L0, ea_s, w_s)
        else:
            X, Z, J = catenary_spans(H, VA, L0, ea, w, jacobian=True)
        VB = VA + w * L0
        TB = np.hypot(H, VB)
        r = np.stack([X - dxs, Z - dz, TB - TBt], axis=-1)
        err = np.maximum(np.hypot(r[..., 0], r[..., 1]) / chord, np.abs(r[..., 2]) / TBt)
        if polish:
            break
        active = active & (err > tol)
        if not np.any(active):
            # one more plain Newton step takes the converged closures to rounding level (a stiff
            # cable turns a closure error of 1e-12 L0 into ~1e-5 N)
            polish = True
            active = np.ones(shape, bool)
        M = np.zeros(shape + (3, 3))
        M[..., :2, :] = J
        TBs = np.where(TB > 0, TB, 1.0)
        M[..., 2, 0] = H / TBs
        M[..., 2, 1] = VB / TBs
        M[..., 2, 2] = w * VB / TBs
        step = -np.linalg.solve(M, r[..., None])[..., 0]
        t = np.ones(shape)
        t = np.where(H + step[..., 0] < 0.1 * H, 0.9 * H / np.maximum(-step[..., 0], 1e-300), t)
        t = np.where(L0 + t * step[..., 2] < 0.5 * L0, 0.5 * L0 / np.maximum(-step[..., 2], 1e-300), t)
        t = np.where(active, t, 0.0)
        H = H + t * step[..., 0]
        VA = VA + t * step[..., 1]
        L0 = L0 + t * step[..., 2]
        it += active
    res_m = np.hypot(X - dxs, Z - dz)
    converged = (res_m <= 1e-10 * chord) & (np.abs(TB - TBt) <= 1e-8 * TBt) & (H > 0)
    return CatenaryResult(dx=dx, dz=dz, unstretched_length=L0, ea=ea, weight_per_length=w, horizontal_force=H,
                          vertical_force_a=VA, vertical_force_b=VB, tension_a=np.hypot(H, VA), tension_b=TB,
                          converged=converged, slack=np.zeros(shape, bool), iterations=it, residual_m=res_m,
                          reason=np.where(converged, "", "no catenary with this end tension spans the ends"))


def _catenary_from_tension_compiled(dx, dz, tension_b, ea, w, initial, tol, max_iterations):
    """catenary_from_tension_b for w > 0: the same Newton, cable by cable, compiled
    (_kernels.catenary_from_tension)."""
    dx, dz, TBt, ea, w = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (dx, dz, tension_b, ea, w)))
    shape = dx.shape
    flat = lambda x: np.ascontiguousarray(np.broadcast_to(np.asarray(x, float), shape)).reshape(-1)  # noqa: E731
    init = initial is not None
    H0, VA0, L00 = (flat(x) for x in initial) if init else (flat(0.0),) * 3
    o = _k.catenary_from_tension_many(flat(dx), flat(dz), flat(TBt), flat(ea), flat(w), init, H0, VA0, L00,
                                      float(tol), int(max_iterations)).reshape(shape + (8,))
    return catenary_result(dx, dz, ea, w, o)


def catenary_result(dx, dz, ea, w, o) -> CatenaryResult:
    """The CatenaryResult of catenary_from_tension_b from the compiled kernel's (..., 8) output
    (_kernels.catenary_from_tension: H, V_A, L0, V_B, T_B, converged, iterations, residual)."""
    H, VA, L0, VB, TB = (o[..., i] for i in range(5))
    shape = H.shape
    converged = o[..., 5] > 0
    return CatenaryResult(dx=dx, dz=dz, unstretched_length=L0, ea=np.broadcast_to(ea, shape),
                          weight_per_length=np.broadcast_to(w, shape), horizontal_force=H,
                          vertical_force_a=VA, vertical_force_b=VB, tension_a=np.hypot(H, VA), tension_b=TB,
                          converged=converged, slack=np.zeros(shape, bool), iterations=o[..., 6].astype(int),
                          residual_m=o[..., 7],
                          reason=_reasons(converged, "no catenary with this end tension spans the ends"))


def _reasons(ok, message: str) -> np.ndarray:
    """np.where(ok, "", message), the same array (dtype included), without np.where's string
    promotion when every entry is ok (the kinematics' common case, a few times a control step)."""
    if ok.all():
        return np.full(ok.shape, "", dtype=f"<U{len(message)}")
    return np.where(ok, "", message)


def _flat(x, shape) -> np.ndarray:
    """x broadcast to shape, C-contiguous float, flattened (a view of x where it already is one)."""
    if not (type(x) is np.ndarray and x.dtype == np.float64 and x.shape == shape and x.flags.c_contiguous):
        x = np.ascontiguousarray(np.broadcast_to(np.asarray(x, float), shape))
    return x.reshape(-1)


def tension_derivatives(cat: CatenaryResult) -> np.ndarray:
    """d(H, V_A, L0)/dT_B (..., 3) of solved catenaries (w > 0) with both ends fixed [1, 1, m/N]: how
    the end forces and the unstretched length change per newton of tension at B (the closure
    Jacobian of Irvine 1981, Eq. 2.32-2.33, with sqrt(H^2 + V_B^2) = T_B, inverted). Compiled
    (_kernels.tension_derivatives)."""
    H = np.asarray(cat.horizontal_force, float)
    flat = lambda x: _flat(x, H.shape)  # noqa: E731
    d = _k.tension_derivatives(flat(H), flat(cat.vertical_force_a), flat(cat.unstretched_length), flat(cat.ea),
                               flat(cat.weight_per_length))
    return d.reshape(H.shape + (3,))

def straight_inextensible(dx, dz):
    """The straight inextensible cable: its length is the chord (...,) [m]."""
    return np.hypot(np.asarray(dx, float), np.asarray(dz, float))


def straight_elastic_length(dx, dz, tension, ea):
    """Unstretched length of a straight elastic cable of tension T: L0 = chord / (1 + T/EA) [m]."""
    return straight_inextensible(dx, dz) / (1.0 + np.asarray(tension, float) / np.asarray(ea, float))


def straight_elastic_tension(dx, dz, unstretched_length, ea):
    """Tension of a straight elastic cable [N]: EA (chord / L0 - 1), and slack flags where <= 0."""
    chord = straight_inextensible(dx, dz)
    T = np.asarray(ea, float) * (chord / np.asarray(unstretched_length, float) - 1.0)
    return np.maximum(T, 0.0), T <= 0

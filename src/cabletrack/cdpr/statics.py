"""Statics of the receiver and tension distribution of the redundant robot (8 cables, 6 DOF).

Wrenches are 6-vectors (force [N], moment [N m]) in W, the moment taken about the receiver's
origin (the translation of T_W_R). The cables balance the load wrench ``w``:

    A t + w = 0,    A = [u_i ; b_i x u_i]  (6 x m),   t_min <= t_i <= t_max,

with u_i the unit direction of cable i's force on the receiver (for a catenary: its tangent at
the attachment point, not the chord) and b_i the attachment point relative to the origin.

Tension distribution, ``method="qp"`` (default): the least-squares QP toward a reference
tension t_ref (default the middle of the range), min |t - t_ref|^2 subject to A t = -w and the
bounds. With t = t0 + N lam (t0 the minimum-norm solution about t_ref, N an orthonormal basis
of the null space of A) the cost is |lam|^2, so for m = 6 + 2 the QP is the point of a convex
polygon nearest the origin, which is found exactly by enumerating its edges and vertices
(Gouttefarde et al. 2015 solve the same 2-D problem by walking the polygon). The solution is a
continuous function of the pose and load wherever the polygon has an interior, so the tensions
vary continuously along a trajectory. For other redundancies scipy's SLSQP is used.
``method="closed_form"``: Pott's improved closed form (the fast path): t = t_ref - A^+ (w + A t_ref),
and cables out of bounds are fixed at the bound one at a time.

References
----------
[1] M. Gouttefarde, J. Lamaury, C. Reichert, T. Bruckmann, "A versatile tension distribution
    algorithm for n-DOF parallel robots driven by n+2 cables", IEEE Trans. Robotics 31(6),
    1444-1457, 2015. doi:10.1109/TRO.2015.2495005
[2] A. Pott, "An improved force distribution algorithm for over-constrained cable-driven
    parallel robots", Computational Kinematics (Mechanisms and Machine Science 15), Springer,
    139-146, 2013. doi:10.1007/978-94-007-7214-4_16
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from ..geometry import cross
from . import _kernels as _k
from .catenary import G0

R_AIR = 287.05  # specific gas constant of dry air [J/(kg K)]


def air_density(site) -> float:
    """Air density [kg/m^3] of the site's typical pressure and temperature (ideal gas)."""
    return float(site.pressure_pa / (R_AIR * (site.temperature_c + 273.15)))


def wind_force(plant, axis_W, wind_velocity_W) -> np.ndarray:
    """Drag on the receiver, (..., 3) [N] in W, by the cross-flow principle.

    axis_W (..., 3): receiver axis (unit) in W; wind_velocity_W (..., 3) [m/s] (where the air
    goes). The wind is split into its parts across (v_n) and along (v_a) the axis; each drives its
    own drag: F = 1/2 rho Cd (L D |v_n| v_n + (pi D^2 / 4) |v_a| v_a), Cd the receiver's
    ``drag_coefficient`` for both (Hoerner gives 0.8 to 1.0 for the flat end of a short cylinder,
    1.0 to 1.2 across it). The one drag law of cabletrack: the workspace check, the controller's
    feed-forward and the twin's true wind all use it.

    Reference: S. F. Hoerner, "Fluid-Dynamic Drag", 1965, ch. 3 (inclined cylinders) and 3-12 (ends).
    """
    rec = plant.receiver
    v = np.asarray(wind_velocity_W, dtype=float)
    a = np.asarray(axis_W, dtype=float)
    v_a = np.sum(v * a, axis=-1, keepdims=True) * a
    v_n = v - v_a
    side = rec.length_m * rec.diameter_m * np.linalg.norm(v_n, axis=-1, keepdims=True) * v_n
    end = 0.25 * np.pi * rec.diameter_m ** 2 * np.linalg.norm(v_a, axis=-1, keepdims=True) * v_a
    return 0.5 * air_density(plant.site) * rec.drag_coefficient * (side + end)


def load_wrench(plant, T_W_R, *, wind_velocity=None, external_wrench=None) -> np.ndarray:
    """The load on the receiver (everything but the cables), (..., 6) [N, N m] in W.

    Weight at the centre of mass, the hoses' constant forces at their attachments, wind drag at
    the receiver's centre for ``wind_velocity`` (..., 3) [m/s], plus ``external_wrench`` (..., 6)
    (force, moment about the receiver origin). Moments about the receiver origin.
    """
    T = np.asarray(T_W_R, dtype=float)
    R = T[..., :3, :3]
    fg, com, hoses = _receiver_loads(plant.receiver)
    F = np.zeros(T.shape[:-2] + (3,))
    M = np.zeros_like(F)
    c = R @ com
    F = F + fg
    M = M + cross(c, fg)
    for fh, att in hoses:
        F = F + fh
        M = M + cross(R @ att, fh)
    if wind_velocity is not None:
        F = F + wind_force(plant, R[..., :, 2], wind_velocity)
    w = np.concatenate([F, M], axis=-1)
    if external_wrench is not None:
        ext = np.asarray(external_wrench, dtype=float)
        if ext.shape[-1:] != (6,):
            raise ValueError(f"external_wrench must have shape (..., 6) (force, moment), got {ext.shape}")
        w = w + ext
    return w


_RECEIVER_LOADS: dict = {}  # id(receiver) -> (receiver, loads); plants are frozen


def _receiver_loads(rec):
    """The receiver's weight (3,) [N], centre of mass (3,) [m] in R and hoses ((force (3,) [N],
    attachment (3,) [m] in R), ...) as arrays, built once per receiver (read-only)."""
    hit = _RECEIVER_LOADS.get(id(rec))
    if hit is not None and hit[0] is rec:
        return hit[1]
    fg = np.array([0.0, 0.0, -rec.mass_kg * G0])
    com = np.asarray(rec.center_of_mass_m, dtype=float)
    hoses = tuple((np.asarray(h.force_n, dtype=float), np.asarray(h.attachment_m, dtype=float)) for h in rec.hoses)
    for a in (fg, com, *(x for h in hoses for x in h)):
        a.flags.writeable = False
    if len(_RECEIVER_LOADS) >= 32:
        _RECEIVER_LOADS.pop(next(iter(_RECEIVER_LOADS)))
    _RECEIVER_LOADS[id(rec)] = (rec, (fg, com, hoses))
    return fg, com, hoses


def structure_matrix(directions, arms) -> np.ndarray:
    """A = [u; b x u], (..., 6, m), from unit force directions u and arms b, both (..., m, 3)."""
    u = np.asarray(directions, dtype=float)
    b = np.asarray(arms, dtype=float)
    return np.swapaxes(np.concatenate([u, cross(b, u)], axis=-1), -1, -2)


@dataclass
class TensionResult:
    """tensions (..., m) [N]; feasible (...,) bool; reason (...,) str naming cables at bounds when
    infeasible; margin_n (...,) least distance of a tension to its bounds [N] (negative: violation);
    residual_n (...,) |A t + w| [N, N m]; method str."""

    tensions: np.ndarray
    feasible: np.ndarray
    reason: np.ndarray
    margin_n: np.ndarray
    residual_n: np.ndarray
    method: str


def _bounds(lo, hi, shape):
    return np.broadcast_to(np.asarray(lo, float), shape), np.broadcast_to(np.asarray(hi, float), shape)


def _report(t, lo, hi, names, tol):
    """Reason strings naming which cable passes which bound (elementwise over poses)."""
    v_lo = lo - t
    v_hi = t - hi
    out = []
    for k in range(t.shape[0]):
        parts = [f"{names[i]} below tension_min by {v_lo[k, i]:.0f} N" for i in np.where(v_lo[k] > tol)[0]]
        parts += [f"{names[i]} above tension_max by {v_hi[k, i]:.0f} N" for i in np.where(v_hi[k] > tol)[0]]
        out.append("; ".join(parts))
    return np.array(out, dtype=object)


def infeasibility_report(t, lo, hi, names, tol_n: float = 1e-6) -> np.ndarray:
    """Why infeasible tensions t (n, m) [N] are: the cables past their bounds lo, hi (n, m), else
    (balanced but not within the bounds' tolerance) a rank-deficient structure matrix; (n,) str."""
    reason = _report(t, lo, hi, names, tol_n)
    return np.where(reason == "", "the cables cannot balance the load (rank deficient)", reason).astype(object)


def distribute_tensions(A, w, t_min, t_max, *, t_ref=None, method: str = "qp", names=None,
                        tol_n: float = 1e-6, weights=None) -> TensionResult:
    """Tensions t (..., m) [N] with A t + w = 0 within [t_min, t_max], closest to t_ref.

    Parameters
    ----------
    A : (..., 6, m) structure matrix (unit cable forces on the receiver and their moments).
    w : (..., 6) [N, N m] load wrench.
    t_min, t_max : scalars or (..., m) [N] bounds. t_ref : reference tension [N], default midrange.
    method : "qp" (least squares toward t_ref, continuous) or "closed_form" (Pott 2013).
    names : cable names for the infeasibility report.
    weights : optional (..., m) > 0: minimise sum W_i (t_i - t_ref_i)^2 instead (used by the IK's
        Newton-KKT steps for the catenary's curvature).
    """
    if method not in ("qp", "closed_form"):
        raise ValueError(f"method must be 'qp' or 'closed_form', got {method!r}")
    A = np.asarray(A, dtype=float)
    w = np.asarray(w, dtype=float)
    batch = np.broadcast_shapes(A.shape[:-2], w.shape[:-1])
    m = A.shape[-1]
    A = np.broadcast_to(A, batch + (6, m)).reshape(-1, 6, m)
    w = np.broadcast_to(w, batch + (6,)).reshape(-1, 6)
    n = A.shape[0]
    lo, hi = _bounds(t_min, t_max, batch + (m,))
    lo, hi = lo.reshape(n, m), hi.reshape(n, m)
    tr = 0.5 * (lo + hi) if t_ref is None else np.broadcast_to(np.asarray(t_ref, float), (n, m))
    names = names or [f"cable {i}" for i in range(m)]
    if weights is None:
        sw = np.ones((n, m))
    else:
        sw = np.sqrt(np.broadcast_to(np.asarray(weights, float), batch + (m,)).reshape(n, m))
    As, los, his, trs = A / sw[:, None, :], lo * sw, hi * sw, tr * sw
    if method == "closed_form":
        t = _improved_closed_form(As, w, los, his, trs) / sw
    elif m - 6 == 2:  # the common case (8 cables): compiled, the same enumeration as _qp_polygon
        t = _k.qp_polygon2(np.ascontiguousarray(As), np.ascontiguousarray(w), np.ascontiguousarray(los),
                           np.ascontiguousarray(his), np.ascontiguousarray(trs)) / sw
    elif m - 6 == 1:
        t = _qp_polygon(As, w, los, his, trs) / sw
    else:
        t = _qp_slsqp(As, w, los, his, trs) / sw
    res = np.linalg.norm(np.einsum("nij,nj->ni", A, t) + w, axis=-1)
    margin = np.min(np.minimum(t - lo, hi - t), axis=-1)
    wscale = 1e-9 * (np.linalg.norm(w, axis=-1) + np.max(hi, axis=-1))
    feasible = (margin >= -tol_n) & (res <= np.maximum(wscale, tol_n))
    reason = np.full(n, "", dtype=object)
    bad = np.where(~feasible)[0]
    if bad.size:
        reason[bad] = infeasibility_report(t[bad], lo[bad], hi[bad], names, tol_n)
    sh = lambda x, extra=(): x.reshape(batch + extra)  # noqa: E731
    return TensionResult(tensions=sh(t, (m,)), feasible=sh(feasible), reason=sh(reason.astype(str)),
                         margin_n=sh(margin), residual_n=sh(res), method=method)


def _particular_and_null(A, w, tr):
    U, S, Vt = np.linalg.svd(A)  # A (n, 6, m)
    r = A.shape[-2]
    rhs = -w - np.einsum("nij,nj->ni", A, tr)
    # minimum-norm solution of A x = rhs
    c = np.einsum("nji,nj->ni", U, rhs) / np.where(S > 1e-12 * S[:, :1], S, np.inf)
    x = np.einsum("nji,nj->ni", Vt[:, :r, :], c)
    N = np.swapaxes(Vt[:, r:, :], -1, -2)  # (n, m, k)
    return tr + x, N


def _qp_polygon(A, w, lo, hi, tr):
    """Exact QP for a null space of dimension 1 or 2: the nearest point of the polygon to 0."""
    t0, N = _particular_and_null(A, w, tr)
    n, m, k = N.shape
    # constraints G lam <= h: N lam <= hi - t0 and -N lam <= t0 - lo
    G = np.concatenate([N, -N], axis=1)  # (n, 2m, k)
    h = np.concatenate([hi - t0, t0 - lo], axis=1)  # (n, 2m)
    cands = [np.zeros((n, 1, k))]
    gn = np.sum(G * G, axis=-1)
    gn_s = np.where(gn > 1e-24, gn, np.inf)
    cands.append((h / gn_s)[..., None] * G)  # projections of 0 on each line
    if k == 2:
        pairs = np.array(list(combinations(range(2 * m), 2)))
        G1, G2 = G[:, pairs[:, 0]], G[:, pairs[:, 1]]
        det = G1[..., 0] * G2[..., 1] - G1[..., 1] * G2[..., 0]
        ok = np.abs(det) > 1e-12
        dets = np.where(ok, det, 1.0)
        h1, h2 = h[:, pairs[:, 0]], h[:, pairs[:, 1]]
        lx = (h1 * G2[..., 1] - h2 * G1[..., 1]) / dets
        ly = (G1[..., 0] * h2 - G2[..., 0] * h1) / dets
        v = np.stack([lx, ly], axis=-1)
        v = np.where(ok[..., None], v, 1e30)
        cands.append(v)
    C = np.concatenate(cands, axis=1)  # (n, nc, k)
    viol = np.max(np.einsum("nij,ncj->nci", G, C) - h[:, None, :], axis=-1)  # (n, nc)
    scale = 1e-9 * (np.abs(h).max(axis=-1, keepdims=True) + 1.0)
    cost = np.sum(C * C, axis=-1)
    feas = viol <= scale
    cost_f = np.where(feas, cost, np.inf)
    best = np.argmin(cost_f, axis=-1)
    # infeasible: least worst violation (the report then names the cables at fault)
    worst = np.argmin(np.where(np.isfinite(viol), viol, np.inf), axis=-1)
    any_f = np.any(feas, axis=-1)
    idx = np.where(any_f, best, worst)
    lam = C[np.arange(n), idx]
    return t0 + np.einsum("nmk,nk->nm", N, lam)


def _qp_slsqp(A, w, lo, hi, tr):
    from scipy.optimize import minimize

    t0, N = _particular_and_null(A, w, tr)
    out = np.empty_like(t0)
    for i in range(t0.shape[0]):
        k = N.shape[-1]
        cons = {"type": "ineq", "fun": lambda l, i=i: np.concatenate([hi[i] - t0[i] - N[i] @ l, t0[i] + N[i] @ l - lo[i]]),
                "jac": lambda l, i=i: np.concatenate([-N[i], N[i]])}
        r = minimize(lambda l: l @ l, np.zeros(k), jac=lambda l: 2 * l, constraints=[cons], method="SLSQP")
        out[i] = t0[i] + N[i] @ r.x
    return out


def _improved_closed_form(A, w, lo, hi, tr):
    """Pott 2013: closed form about the mid tension, fixing the worst violator at its bound."""
    n, _, m = A.shape
    fixed = np.zeros((n, m), bool)
    val = np.zeros((n, m))
    t = tr.copy()
    for _ in range(m - 5):
        free = ~fixed
        Af = A * free[:, None, :]
        wf = w + np.einsum("nij,nj->ni", A, np.where(fixed, val, 0.0))
        pinv = np.linalg.pinv(Af)
        tf = tr - np.einsum("nij,nj->ni", pinv, wf + np.einsum("nij,nj->ni", Af, tr))
        t = np.where(fixed, val, tf)
        v = np.maximum(lo - t, t - hi)
        v = np.where(fixed, -np.inf, v)
        worst = np.argmax(v, axis=-1)
        bad = v[np.arange(n), worst] > 0
        can = np.sum(free, axis=-1) > 6
        step = bad & can
        if not np.any(step):
            break
        rows = np.where(step)[0]
        cols = worst[rows]
        fixed[rows, cols] = True
        val[rows, cols] = np.clip(t[rows, cols], lo[rows, cols], hi[rows, cols])
    return t

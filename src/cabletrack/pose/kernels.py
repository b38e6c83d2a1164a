"""Compiled (numba) inner loops of the pose measurement, for cameras that are all pinholes.

- ``lm_pinhole``: the Levenberg-Marquardt loop of ``solve.py`` (same steps, damping, acceptance
  and stopping rules, same robust weights as ``cabletrack.geometry.robust``), residuals and
  analytic Jacobians ``J_point @ [-[R p_R]x, I]`` point by point through
  ``cabletrack.camera.kernels.project_point`` (the compiled pinhole of the one camera model).
- ``score_hypotheses``: the cold start's count of the blobs that each hypothesis pose explains
  over all cameras (``cold_start._score_all_cameras``), with an early exit once a hypothesis can
  no longer reach the score it needs.

``solve.py`` and ``cold_start.py`` fall back to their numpy code for other camera models.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from cabletrack.camera.kernels import project_point

LOSS_CODES = {"linear": 0, "huber": 1, "cauchy": 2}
STOP_NAMES = ("max iterations", "no decrease", "converged")


@nb.njit(cache=True, nogil=True)
def _exp_so3_left(w0, w1, w2, R, out):
    """out = exp([w]x) R (``cabletrack.geometry.exp_so3``: Rodrigues, the series below 1e-6 rad)."""
    th = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if th < 1e-6:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / (th * th)
    # I + a K + b K^2 with K = [w]x, K^2 = w w^T - |w|^2 I
    E00 = 1.0 + b * (w0 * w0 - th * th)
    E11 = 1.0 + b * (w1 * w1 - th * th)
    E22 = 1.0 + b * (w2 * w2 - th * th)
    E01, E10 = b * w0 * w1 - a * w2, b * w0 * w1 + a * w2
    E02, E20 = b * w0 * w2 + a * w1, b * w0 * w2 - a * w1
    E12, E21 = b * w1 * w2 - a * w0, b * w1 * w2 + a * w0
    for k in range(3):
        out[0, k] = E00 * R[0, k] + E01 * R[1, k] + E02 * R[2, k]
        out[1, k] = E10 * R[0, k] + E11 * R[1, k] + E12 * R[2, k]
        out[2, k] = E20 * R[0, k] + E21 * R[1, k] + E22 * R[2, k]


@nb.njit(cache=True, nogil=True)
def _solve6(A, g):
    """A x = g by Gaussian elimination with partial pivoting; (x, ok) (ok False: singular)."""
    n = A.shape[0]
    M = A.copy()
    x = g.copy()
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        if M[p, k] == 0.0 or not np.isfinite(M[p, k]):
            return x, False
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            for j in range(k, n):
                M[i, j] -= f * M[k, j]
            x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        s = x[k]
        for j in range(k + 1, n):
            s -= M[k, j] * x[j]
        x[k] = s / M[k, k]
    return x, True


@nb.njit(cache=True, nogil=True)
def _evaluate(Rc, tc, lin, kd, lim2, size, P, uv, sigma, ci, R, t, r, valid, J):
    """Normalised residuals r (n, 2), validity (n,) and Jacobians J (n, 2, 6) at (R, t), in place."""
    Jp = np.empty((2, 3))
    for i in range(P.shape[0]):
        a0 = R[0, 0] * P[i, 0] + R[0, 1] * P[i, 1] + R[0, 2] * P[i, 2]
        a1 = R[1, 0] * P[i, 0] + R[1, 1] * P[i, 1] + R[1, 2] * P[i, 2]
        a2 = R[2, 0] * P[i, 0] + R[2, 1] * P[i, 1] + R[2, 2] * P[i, 2]
        u, v, ok = project_point(Rc, tc, lin, kd, lim2, size, ci[i], a0 + t[0], a1 + t[1], a2 + t[2], False, Jp)
        valid[i] = ok
        s = sigma[i]
        if not ok:
            r[i, 0] = r[i, 1] = np.nan
            for q in range(2):
                for k in range(6):
                    J[i, q, k] = np.nan
            continue
        r[i, 0] = (uv[i, 0] - u) / s
        r[i, 1] = (uv[i, 1] - v) / s
        for q in range(2):
            # d p_W / d dr = -[a]x: column k is e_k x a
            J[i, q, 0] = (Jp[q, 2] * a1 - Jp[q, 1] * a2) / s
            J[i, q, 1] = (Jp[q, 0] * a2 - Jp[q, 2] * a0) / s
            J[i, q, 2] = (Jp[q, 1] * a0 - Jp[q, 0] * a1) / s
            J[i, q, 3] = Jp[q, 0] / s
            J[i, q, 4] = Jp[q, 1] / s
            J[i, q, 5] = Jp[q, 2] / s


@nb.njit(cache=True, nogil=True)
def _cost_weights(r, valid, mask, loss, c, w):
    """Robust cost and IRLS weights w (n,) in place (``cabletrack.geometry.robust.robust_loss``);
    loss 0 linear, 1 huber, 2 cauchy."""
    cost = 0.0
    for i in range(r.shape[0]):
        if not (valid[i] and mask[i]):
            w[i] = 0.0
            continue
        s2 = r[i, 0] * r[i, 0] + r[i, 1] * r[i, 1]
        if loss == 1:
            s = math.sqrt(s2)
            if s <= c:
                cost += s2
                w[i] = 1.0
            else:
                cost += 2 * c * s - c * c
                w[i] = c / max(s, 1e-300)
        elif loss == 2:
            cost += c * c * math.log1p(s2 / (c * c))
            w[i] = 1.0 / (1.0 + s2 / (c * c))
        else:
            cost += s2
            w[i] = 1.0
    return cost


@nb.njit(cache=True, nogil=True)
def lm_pinhole(Rc, tc, lin, kd, lim2, size, P, uv, sigma, ci, R0, t0, mask, loss, loss_scale, iters, lever):
    """Levenberg-Marquardt on the pose from (R0, t0), the loop of ``solve._solve_pose``'s ``lm``.

    P (n, 3) the observations' LED positions in R [m], uv (n, 2) [px], sigma (n,) [px], ci (n,)
    their cameras, mask (n,) the observations used, loss 0/1/2 (linear/huber/cauchy), loss_scale
    [sigma], lever [m] (the rotation's scale in the step test).
    Returns (R, t, r (n, 2), valid (n,), J (n, 2, 6), w (n,), cost, iterations, stop code).
    """
    n = P.shape[0]
    R, t = R0.copy(), t0.copy()
    r, valid, J, w = np.empty((n, 2)), np.zeros(n, np.bool_), np.empty((n, 2, 6)), np.empty(n)
    r1, valid1, J1, w1 = np.empty((n, 2)), np.zeros(n, np.bool_), np.empty((n, 2, 6)), np.empty(n)
    _evaluate(Rc, tc, lin, kd, lim2, size, P, uv, sigma, ci, R, t, r, valid, J)
    cost = _cost_weights(r, valid, mask, loss, loss_scale, w)
    lam = 1e-6
    it, stop = 0, 0
    H = np.zeros((6, 6))
    g = np.zeros(6)
    A = np.zeros((6, 6))
    dx = np.zeros(6)
    R1, t1 = np.empty((3, 3)), np.empty(3)
    for it in range(1, iters + 1):
        H[:] = 0.0
        g[:] = 0.0
        for i in range(n):
            if w[i] == 0.0:
                continue
            for q in range(2):
                rq = r[i, q] * w[i]
                for a in range(6):
                    Ja = J[i, q, a]
                    g[a] += Ja * rq
                    Jaw = Ja * w[i]
                    for b in range(a, 6):
                        H[a, b] += Jaw * J[i, q, b]
        for a in range(6):
            for b in range(a):
                H[a, b] = H[b, a]
        improved = False
        rel = 0.0
        drop = 0.0
        for _ in range(24):
            for a in range(6):
                for b in range(6):
                    A[a, b] = H[a, b]
                A[a, a] += lam * (H[a, a] + 1e-12)
            dx, ok = _solve6(A, g)
            if not ok:
                lam *= 10
                continue
            _exp_so3_left(dx[0], dx[1], dx[2], R, R1)
            for k in range(3):
                t1[k] = t[k] + dx[3 + k]
            _evaluate(Rc, tc, lin, kd, lim2, size, P, uv, sigma, ci, R1, t1, r1, valid1, J1)
            c1 = _cost_weights(r1, valid1, mask, loss, loss_scale, w1)
            nuse1 = 0
            for i in range(n):
                if valid1[i] and mask[i]:
                    nuse1 += 1
            nuse0 = 0
            for i in range(n):
                if valid[i] and mask[i]:
                    nuse0 += 1
            if c1 <= cost and nuse1 >= nuse0:
                improved = True
                rel = (cost - c1) / max(cost, 1e-300)
                drop = cost - c1
                R, R1 = R1, R
                t, t1 = t1, t
                cost = c1
                r, r1 = r1, r
                valid, valid1 = valid1, valid
                J, J1 = J1, J
                w, w1 = w1, w
                lam = max(lam / 10, 1e-12)
                break
            lam *= 10
        if not improved:
            stop = 1
            break
        step = math.sqrt(dx[0] ** 2 + dx[1] ** 2 + dx[2] ** 2) * lever + math.sqrt(dx[3] ** 2 + dx[4] ** 2 + dx[5] ** 2)
        # a drop of the cost below 0.005 (sigma-normalised squares): the last step was below 0.07
        # sigma, and Gauss-Newton's next one would be far smaller still
        if step < 1e-8 or rel < 1e-7 or drop < 0.005:
            stop = 2
            break
    return R, t, r, valid, J, w, cost, it, stop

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


@nb.njit(cache=True, nogil=True)
def score_hypotheses(Rc, tc, lin, kd, lim2, size, centres, R, t, P, D, coslim, cams, boff, buv, gate_px, soft,
                     floor=0.0, floor_frac=0.0):
    """Blobs explained by each hypothesis pose (R (H, 3, 3), t (H, 3)) over the cameras ``cams``
    (k,), the blobs of cams[q] being buv[boff[q]:boff[q + 1]] (b, 2) [px]: ``cold_start._score_all_cameras``.

    Per camera a blob counts once and an LED once (the smaller of the two one-sided counts of
    pairs nearer than ``gate_px``); LEDs whose emission cone (cos of half angle plus margin
    ``coslim`` (m,)) turns away from the camera, or that leave its image, do not count. ``soft``:
    each LED counts 1 - (d / gate_px)^2 for its nearest blob at d < gate_px instead. Returns (H,).

    Early exit (counts only): a hypothesis stops being counted once it cannot reach
    max(``floor``, ``floor_frac`` x the best count so far) even if every remaining blob counted;
    its value is then the partial count, below that bar (exact counts for all that reach it).
    """
    H = R.shape[0]
    m = P.shape[0]
    out = np.zeros(H)
    nomat = np.empty((0, 3))
    g2 = gate_px * gate_px
    maxb = 0
    nblobs = 0
    for q in range(cams.shape[0]):
        maxb = max(maxb, boff[q + 1] - boff[q])
        nblobs += boff[q + 1] - boff[q]
    hit = np.zeros(maxb, np.bool_)
    best_so_far = 0.0
    for h in range(H):
        total = 0.0
        left = nblobs
        bar = max(floor, floor_frac * best_so_far)
        for q in range(cams.shape[0]):
            if not soft and total + left < bar:
                break
            left -= boff[q + 1] - boff[q]
            c = cams[q]
            b0, b1 = boff[q], boff[q + 1]
            if b1 == b0:
                continue
            hit[: b1 - b0] = False
            nled = 0
            soft_sum = 0.0
            for l in range(m):
                px = R[h, 0, 0] * P[l, 0] + R[h, 0, 1] * P[l, 1] + R[h, 0, 2] * P[l, 2] + t[h, 0]
                py = R[h, 1, 0] * P[l, 0] + R[h, 1, 1] * P[l, 1] + R[h, 1, 2] * P[l, 2] + t[h, 1]
                pz = R[h, 2, 0] * P[l, 0] + R[h, 2, 1] * P[l, 1] + R[h, 2, 2] * P[l, 2] + t[h, 2]
                dx = R[h, 0, 0] * D[l, 0] + R[h, 0, 1] * D[l, 1] + R[h, 0, 2] * D[l, 2]
                dy = R[h, 1, 0] * D[l, 0] + R[h, 1, 1] * D[l, 1] + R[h, 1, 2] * D[l, 2]
                dz = R[h, 2, 0] * D[l, 0] + R[h, 2, 1] * D[l, 1] + R[h, 2, 2] * D[l, 2]
                vx, vy, vz = centres[c, 0] - px, centres[c, 1] - py, centres[c, 2] - pz
                nv = max(math.sqrt(vx * vx + vy * vy + vz * vz), 1e-12)
                if (dx * vx + dy * vy + dz * vz) / nv < coslim[l]:
                    continue
                u, v, ok = project_point(Rc, tc, lin, kd, lim2, size, c, px, py, pz, True, nomat)
                if not ok:
                    continue
                if soft:
                    best = g2
                    for j in range(b0, b1):
                        d2 = (buv[j, 0] - u) ** 2 + (buv[j, 1] - v) ** 2
                        if d2 < best:
                            best = d2
                    if best < g2:
                        soft_sum += 1.0 - best / g2
                    continue
                near = False
                for j in range(b0, b1):
                    if (buv[j, 0] - u) ** 2 + (buv[j, 1] - v) ** 2 < g2:
                        near = True
                        hit[j - b0] = True
                nled += near
            if soft:
                total += soft_sum
            else:
                nb_ = 0
                for j in range(b1 - b0):
                    nb_ += hit[j]
                total += min(nled, nb_)
        out[h] = total
        best_so_far = max(best_so_far, total)
    return out


@nb.njit(cache=True, nogil=True)
def _segment_hits_cylinder(ax, ay, az, bx, by, bz, radius, half_length):
    """``cabletrack.geometry.intersect.segment_hits_cylinder`` for one segment (eps 1e-9)."""
    tiny, eps = 1e-15, 1e-9
    dx, dy, dz = bx - ax, by - ay, bz - az
    inside_slab = abs(az) <= half_length
    if abs(dz) > tiny:
        t1 = (-half_length - az) / dz
        t2 = (half_length - az) / dz
        tz_lo, tz_hi = min(t1, t2), max(t1, t2)
    else:
        tz_lo, tz_hi = (-np.inf, np.inf) if inside_slab else (np.inf, -np.inf)
    A = dx * dx + dy * dy
    B = 2 * (ax * dx + ay * dy)
    C = ax * ax + ay * ay - radius * radius
    disc = B * B - 4 * A * C
    if A > tiny:
        if disc < 0:
            tc_lo, tc_hi = np.inf, -np.inf
        else:
            sq = math.sqrt(disc)
            tc_lo, tc_hi = (-B - sq) / (2 * A), (-B + sq) / (2 * A)
    else:
        tc_lo, tc_hi = (-np.inf, np.inf) if C <= 0 else (np.inf, -np.inf)
    lo = max(tz_lo, tc_lo, eps)
    hi = min(tz_hi, tc_hi, 1 - eps)
    return lo < hi


@nb.njit(cache=True, nogil=True)
def predict_leds(Rc, tc, lin, kd, lim2, size, centres, P, D, coslim, body_radius, body_half_length, R, t):
    """``pose.visibility.visible_leds``: uv (c, m, 2) [px] (NaN where not projectable within the
    image) and visible (c, m) of every LED in every camera at the pose (R, t); the rule of
    ``cabletrack.camera.visibility.emitter_visibility`` (cone, body) and the image."""
    return _predict(Rc, tc, lin, kd, lim2, size, centres, P, D, coslim, body_radius, body_half_length, R, t, True)


@nb.njit(cache=True, nogil=True)
def _predict(Rc, tc, lin, kd, lim2, size, centres, P, D, coslim, body_radius, body_half_length, R, t, all_uv):
    """``predict_leds``; without ``all_uv`` the LEDs facing away from a camera are not projected
    (uv NaN: the identification reads the uv of visible LEDs only, and half of them face away)."""
    nc, m = centres.shape[0], P.shape[0]
    uv = np.empty((nc, m, 2))
    vis = np.zeros((nc, m), np.bool_)
    nomat = np.empty((0, 3))
    for c in range(nc):
        # the camera centre in R
        ex, ey, ez = centres[c, 0] - t[0], centres[c, 1] - t[1], centres[c, 2] - t[2]
        cx = R[0, 0] * ex + R[1, 0] * ey + R[2, 0] * ez
        cy = R[0, 1] * ex + R[1, 1] * ey + R[2, 1] * ez
        cz = R[0, 2] * ex + R[1, 2] * ey + R[2, 2] * ez
        for l in range(m):
            vx, vy, vz = cx - P[l, 0], cy - P[l, 1], cz - P[l, 2]
            dist = max(math.sqrt(vx * vx + vy * vy + vz * vz), 1e-12)
            facing = (vx * D[l, 0] + vy * D[l, 1] + vz * D[l, 2]) / dist >= coslim[l]
            if not (facing or all_uv):
                uv[c, l, 0] = uv[c, l, 1] = np.nan
                continue
            px = R[0, 0] * P[l, 0] + R[0, 1] * P[l, 1] + R[0, 2] * P[l, 2] + t[0]
            py = R[1, 0] * P[l, 0] + R[1, 1] * P[l, 1] + R[1, 2] * P[l, 2] + t[1]
            pz = R[2, 0] * P[l, 0] + R[2, 1] * P[l, 1] + R[2, 2] * P[l, 2] + t[2]
            u, v, ok = project_point(Rc, tc, lin, kd, lim2, size, c, px, py, pz, True, nomat)
            if ok:
                uv[c, l, 0], uv[c, l, 1] = u, v
            else:
                uv[c, l, 0] = uv[c, l, 1] = np.nan
            if ok and facing and body_radius > 0:
                ok = not _segment_hits_cylinder(P[l, 0], P[l, 1], P[l, 2], cx, cy, cz, body_radius, body_half_length)
            vis[c, l] = ok and facing
    return uv, vis


@nb.njit(cache=True, nogil=True)
def _hungarian(C):
    """Optimal assignment of a (n, m) cost matrix, n <= m (shortest augmenting paths with
    potentials [Kuhn 1955; Jonker and Volgenant 1987]): col (n,) the column of each row."""
    n, m = C.shape
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    p = np.zeros(m + 1, np.int64)
    way = np.zeros(m + 1, np.int64)
    minv = np.empty(m + 1)
    used = np.zeros(m + 1, np.bool_)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv[:] = np.inf
        used[:] = False
        while True:
            used[j0] = True
            i0 = p[j0]
            delta = np.inf
            j1 = 0
            for j in range(1, m + 1):
                if not used[j]:
                    cur = C[i0 - 1, j - 1] - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j] = cur
                        way[j] = j0
                    if minv[j] < delta:
                        delta = minv[j]
                        j1 = j
            for j in range(m + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while True:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
            if j0 == 0:
                break
    col = np.full(n, -1, np.int64)
    for j in range(1, m + 1):
        if p[j] != 0:
            col[p[j] - 1] = j
    return col - 1


@nb.njit(cache=True, nogil=True)
def _assign(D, gate):
    """Gated optimal assignment of blobs (rows) to LEDs (columns) by distance D (b, l) [px]:
    (rows, cols) of the pairs within ``gate``, rows ascending (``linear_sum_assignment`` on
    ``where(D <= gate, D, 1e6)``)."""
    b, l = D.shape
    C = np.where(D <= gate, D, 1e6)
    if b <= l:
        col = _hungarian(C)
        rows = np.arange(b)
        cols = col
    else:
        row = _hungarian(C.T.copy())
        order = np.argsort(row)
        rows = row[order]
        cols = np.arange(l)[order]
    keep = np.zeros(len(rows), np.bool_)
    for k in range(len(rows)):
        keep[k] = D[rows[k], cols[k]] <= gate
    return rows[keep], cols[keep]


@nb.njit(cache=True, nogil=True)
def _common_shift(buv, puv, gate, align):
    """``association._common_shift`` of the blob-minus-prediction vectors (b, l) within ``gate``."""
    b, l = buv.shape[0], puv.shape[0]
    V = np.empty((b * l, 2))
    nv = 0
    for i in range(b):
        for j in range(l):
            x, y = buv[i, 0] - puv[j, 0], buv[i, 1] - puv[j, 1]
            if math.sqrt(x * x + y * y) <= gate:
                V[nv, 0], V[nv, 1] = x, y
                nv += 1
    out = np.zeros(2)
    if nv < 2:
        return out
    best, kbest = -np.inf, 0
    n0 = 0
    for i in range(nv):
        cnt = 0
        for j in range(nv):
            if math.sqrt((V[i, 0] - V[j, 0]) ** 2 + (V[i, 1] - V[j, 1]) ** 2) < align:
                cnt += 1
        ni = math.sqrt(V[i, 0] ** 2 + V[i, 1] ** 2)
        if ni < align:
            n0 += 1
        score = cnt - 1e-6 * ni
        if score > best:
            best, kbest = score, i
    cnt = 0
    sx = sy = 0.0
    for j in range(nv):
        if math.sqrt((V[kbest, 0] - V[j, 0]) ** 2 + (V[kbest, 1] - V[j, 1]) ** 2) < align:
            cnt += 1
            sx += V[j, 0]
            sy += V[j, 1]
    if cnt <= n0:
        return out
    out[0], out[1] = sx / cnt, sy / cnt
    return out


@nb.njit(cache=True, nogil=True)
def associate_cameras(buv, boff, bcam, uv_pred, vis, gate, align, ratio, margin):
    """``association.associate`` for all cameras: the blobs of camera bcam[q] are rows
    boff[q]:boff[q + 1] of buv (b, 2) [px]; uv_pred (c, m, 2), vis (c, m) the predictions.
    Returns (blob row (k,), LED (k,), unambiguous (k,)), cameras in the order given."""
    nmax = buv.shape[0]
    bi = np.empty(nmax, np.int64)
    li = np.empty(nmax, np.int64)
    ok = np.zeros(nmax, np.bool_)
    k = 0
    m = vis.shape[1]
    leds = np.empty(m, np.int64)
    for q in range(bcam.shape[0]):
        c = bcam[q]
        b0, b1 = boff[q], boff[q + 1]
        nl = 0
        for j in range(m):
            if vis[c, j]:
                leds[nl] = j
                nl += 1
        nb_ = b1 - b0
        if nl == 0 or nb_ == 0:
            continue
        P = np.empty((nl, 2))
        for j in range(nl):
            P[j, 0], P[j, 1] = uv_pred[c, leds[j], 0], uv_pred[c, leds[j], 1]
        Bq = buv[b0:b1]
        sx = sy = 0.0
        if align > 0:
            s = _common_shift(Bq, P, gate, align)
            sx, sy = s[0], s[1]
        D = np.empty((nb_, nl))
        for i in range(nb_):
            for j in range(nl):
                D[i, j] = math.sqrt((Bq[i, 0] - P[j, 0] - sx) ** 2 + (Bq[i, 1] - P[j, 1] - sy) ** 2)
        rows, cols = _assign(D, gate)
        for a in range(len(rows)):
            r, cc = rows[a], cols[a]
            d = D[r, cc]
            other = np.inf
            for j in range(nl):
                if j != cc and D[r, j] < other:
                    other = D[r, j]
            for i in range(nb_):
                if i != r and D[i, cc] < other:
                    other = D[i, cc]
            bi[k] = b0 + r
            li[k] = leds[cc]
            ok[k] = other >= ratio * d + margin
            k += 1
    return bi[:k], li[:k], ok[:k]


@nb.njit(cache=True, nogil=True)
def unexplained_count(buv, boff, bcam, used_b, used_cl, uv_pred, vis, gate):
    """``association.unexplained_blobs``'s count: per camera, the unused blobs (not ``used_b``)
    paired within ``gate`` [px] by optimal assignment with the predicted visible LEDs that no
    inlier explains (not ``used_cl`` (c, m)); and the LEDs predicted visible in those cameras."""
    n = 0
    n_pred = 0
    m = vis.shape[1]
    for q in range(bcam.shape[0]):
        c = bcam[q]
        b0, b1 = boff[q], boff[q + 1]
        for j in range(m):
            n_pred += vis[c, j]
        rows_b = np.empty(b1 - b0, np.int64)
        nb_ = 0
        for i in range(b0, b1):
            if not used_b[i]:
                rows_b[nb_] = i
                nb_ += 1
        leds = np.empty(m, np.int64)
        nl = 0
        for j in range(m):
            if vis[c, j] and not used_cl[c, j]:
                leds[nl] = j
                nl += 1
        if nb_ == 0 or nl == 0:
            continue
        D = np.empty((nb_, nl))
        for i in range(nb_):
            for j in range(nl):
                D[i, j] = math.sqrt((buv[rows_b[i], 0] - uv_pred[c, leds[j], 0]) ** 2
                                    + (buv[rows_b[i], 1] - uv_pred[c, leds[j], 1]) ** 2)
        rows, cols = _assign(D, gate)
        n += len(rows)
    return n, n_pred


@nb.njit(cache=True, nogil=True)
def solve_pinhole(Rc, tc, lin, kd, lim2, size, P, uv, sigma, ci, R0, t0, loss, loss_scale, iters, lever,
                  outlier_sigma, max_condition):
    """``solve._solve_pose``'s estimate: the robust loop, the outlier cut at ``outlier_sigma``, the
    plain least-squares polish on the inliers (when outliers were dropped or weights were below
    one), then the inliers' information matrix, its scaled condition number and its inverse.

    Returns (R, t, r, valid, J, inlier (n,), iterations, stop code, polish stop code (-1: none),
    H (6, 6), condition, covariance (6, 6) (NaN unless the condition is below ``max_condition``))."""
    n = P.shape[0]
    mask = np.ones(n, np.bool_)
    R, t, r, valid, J, w, cost, it1, stop = lm_pinhole(Rc, tc, lin, kd, lim2, size, P, uv, sigma, ci, R0, t0, mask,
                                                       loss, loss_scale, iters, lever)
    inl = np.zeros(n, np.bool_)
    polish = False
    for i in range(n):
        s = math.sqrt(r[i, 0] ** 2 + r[i, 1] ** 2) if valid[i] else np.inf
        inl[i] = valid[i] and s <= outlier_sigma
        if loss != 0 and not (inl[i] and s <= 2 * loss_scale):
            polish = True
    it2, stop2 = 0, -1
    if polish:
        R, t, r, valid, J, w, cost, it2, stop2 = lm_pinhole(Rc, tc, lin, kd, lim2, size, P, uv, sigma, ci, R, t, inl,
                                                            0, loss_scale, 10, lever)
        for i in range(n):
            inl[i] = valid[i] and math.sqrt(r[i, 0] ** 2 + r[i, 1] ** 2) <= outlier_sigma
    H = np.zeros((6, 6))
    for i in range(n):
        if inl[i]:
            for q in range(2):
                for a in range(6):
                    for b in range(6):
                        H[a, b] += J[i, q, a] * J[i, q, b]
    d = np.array([1.0 / lever] * 3 + [1.0] * 3)
    Hs = H * np.outer(d, d)
    cond = np.inf
    cov = np.full((6, 6), np.nan)
    if np.all(np.isfinite(Hs)):
        ev = np.linalg.eigvalsh(Hs)
        if ev[0] > 0:
            cond = ev[-1] / ev[0]
            if cond < max_condition:
                cov = np.linalg.inv(H)
    return R, t, r, valid, J, inl, it1 + it2, stop, stop2, H, cond, cov


@nb.njit(cache=True, nogil=True)
def associate_pose(Rc, tc, lin, kd, lim2, size, centres, P, D, coslim, body_radius, body_half_length, R, t,
                   order, bcam, boff, buv, gate, align, ratio, margin):
    """``association.associate`` in one call: ``predict_leds`` at (R, t), ``associate_cameras``
    on the blobs grouped by camera (``Blobs.by_camera``: order, bcam, boff, buv), the blob rows
    mapped back through ``order``, and the ambiguous pairs
    dropped unless fewer than 4 would remain. Returns (blob index (k,), LED (k,), n_ambiguous)."""
    uv_pred, vis = _predict(Rc, tc, lin, kd, lim2, size, centres, P, D, coslim, body_radius, body_half_length,
                            R, t, False)
    b, l, ok = associate_cameras(buv, boff, bcam, uv_pred, vis, gate, align, ratio, margin)
    n_ok = 0
    for k in range(len(ok)):
        n_ok += ok[k]
    keep_all = n_ok < 4
    bo = np.empty(len(b), np.int64)
    lo = np.empty(len(b), np.int64)
    k2 = 0
    for k in range(len(b)):
        if keep_all or ok[k]:
            bo[k2] = order[b[k]]
            lo[k2] = l[k]
            k2 += 1
    return bo[:k2], lo[:k2], len(ok) - n_ok


@nb.njit(cache=True, nogil=True)
def unexplained_pose(Rc, tc, lin, kd, lim2, size, centres, P, D, coslim, body_radius, body_half_length, R, t,
                     order, bcam, boff, buv, camera_index, blob_index, led_index, gate):
    """``association.unexplained_blobs`` in one call: ``predict_leds`` at (R, t), the blobs and
    (camera, LED) pairs that the result uses (``blob_index``, ``led_index``; the frame's
    ``camera_index``), then ``unexplained_count`` on the blobs grouped by camera (``Blobs.by_camera``)."""
    uv_pred, vis = _predict(Rc, tc, lin, kd, lim2, size, centres, P, D, coslim, body_radius, body_half_length,
                            R, t, False)
    used = np.zeros(camera_index.shape[0], np.bool_)
    used_cl = np.zeros(vis.shape, np.bool_)
    for k in range(blob_index.shape[0]):
        used[blob_index[k]] = True
        used_cl[camera_index[blob_index[k]], led_index[k]] = True
    used_b = np.empty(order.shape[0], np.bool_)
    for i in range(order.shape[0]):
        used_b[i] = used[order[i]]
    return unexplained_count(buv, boff, bcam, used_b, used_cl, uv_pred, vis, gate)


@nb.njit(cache=True, nogil=True)
def inlier_summary(r, sigma, inl, ci, li, n_cameras, n_leds):
    """The solve's figures over the inliers: (count, cameras used, LEDs used, rms [px] (NaN
    without inliers), chi-square (sum of squared normalised residuals, NaN without inliers))."""
    cam_seen = np.zeros(n_cameras, np.bool_)
    led_seen = np.zeros(n_leds, np.bool_)
    n_in = 0
    s2px = 0.0
    chi2 = 0.0
    for i in range(r.shape[0]):
        if not inl[i]:
            continue
        n_in += 1
        cam_seen[ci[i]] = True
        led_seen[li[i]] = True
        a, b = r[i, 0], r[i, 1]
        chi2 += a * a + b * b
        s = sigma[i]
        s2px += (a * s) ** 2 + (b * s) ** 2
    if n_in == 0:
        return 0, 0, 0, np.nan, np.nan
    return n_in, cam_seen.sum(), led_seen.sum(), math.sqrt(s2px / n_in), chi2


@nb.njit(cache=True, nogil=True)
def _quartic(v, A4, A3, A2, A1, A0):
    return (((A4 * v + A3) * v + A2) * v + A1) * v + A0


@nb.njit(cache=True, nogil=True)
def _cubic_real_roots(A, B, C, out):
    """Real roots of x^3 + A x^2 + B x + C into out (3,), ascending (Cardano / the trigonometric
    form); returns their count."""
    p = B - A * A / 3.0
    q = 2.0 * A * A * A / 27.0 - A * B / 3.0 + C
    s = -A / 3.0
    D = (q / 2.0) ** 2 + (p / 3.0) ** 3
    if D > 0:
        r = math.sqrt(D)
        a, b = -q / 2.0 + r, -q / 2.0 - r
        out[0] = math.copysign(abs(a) ** (1.0 / 3.0), a) + math.copysign(abs(b) ** (1.0 / 3.0), b) + s
        return 1
    if p == 0.0:
        out[0] = s
        return 1
    m = 2.0 * math.sqrt(-p / 3.0)
    arg = min(1.0, max(-1.0, 3.0 * q / (p * m)))
    th = math.acos(arg) / 3.0
    # cos(th - 4 pi / 3) <= cos(th - 2 pi / 3) <= cos(th) for th in [0, pi / 3]: ascending order
    out[0] = m * math.cos(th - 4.0 * math.pi / 3.0) + s
    out[1] = m * math.cos(th - 2.0 * math.pi / 3.0) + s
    out[2] = m * math.cos(th) + s
    return 3


@nb.njit(cache=True, nogil=True)
def _quartic_real_roots(A4, A3, A2, A1, A0, out, crit, edges):
    """Candidate real roots of A4 v^4 + ... + A0 into out (7,): every root bracketed between the
    derivative's real roots (bisection and Newton), then those critical points where the quartic
    nearly touches zero (a near-double root that rounding turned into a complex pair: the true
    pose of a noisy view can sit there; the caller's triangle test rejects the rest). Count."""
    a, b, c, d = A3 / A4, A2 / A4, A1 / A4, A0 / A4
    crit = np.empty(3)
    nc = _cubic_real_roots(0.75 * a, 0.5 * b, 0.25 * c, crit)
    # Fujiwara's bound on the roots' magnitude (tighter than Cauchy's: fewer bisections)
    bound = 2.0 * max(abs(a), math.sqrt(abs(b)), abs(c) ** (1.0 / 3.0), (0.5 * abs(d)) ** 0.25) * (1 + 1e-12) + 1e-300
    edges = np.empty(5)
    edges[0] = -bound
    for k in range(nc):
        edges[k + 1] = min(max(crit[k], -bound), bound)
    edges[nc + 1] = bound
    n = 0
    for k in range(nc + 1):
        lo, hi = edges[k], edges[k + 1]
        flo, fhi = _quartic(lo, 1.0, a, b, c, d), _quartic(hi, 1.0, a, b, c, d)
        if flo == 0.0:
            out[n] = lo
            n += 1
            continue
        if flo * fhi > 0 or hi <= lo:
            continue
        x = 0.5 * (lo + hi)
        for _ in range(60):
            fx = _quartic(x, 1.0, a, b, c, d)
            if fx == 0.0:
                break
            if (fx < 0) == (flo < 0):
                lo = x
            else:
                hi = x
            df = ((4.0 * x + 3.0 * a) * x + 2.0 * b) * x + c
            xn = x - fx / df if df != 0.0 else lo - 1.0
            if not (lo < xn < hi):
                xn = 0.5 * (lo + hi)
            if abs(xn - x) <= 1e-13 * max(1.0, abs(x)):
                x = xn
                break
            x = xn
        out[n] = x
        n += 1
    for k in range(nc):
        x = crit[k]
        scale = 1.0 + abs(d) + abs(c * x) + abs(b * x * x) + abs(a * x ** 3) + x ** 4
        if abs(_quartic(x, 1.0, a, b, c, d)) < 1e-6 * scale:
            out[n] = x
            n += 1
    return n


@nb.njit(cache=True, nogil=True)
def _frame(M, F):
    """Orthonormal frame F (3, 3) (columns) of the triangle of M's rows: x along M0 M1, z its
    normal; False when the triangle is flat. No temporaries (called per P3P root)."""
    e0, e1_, e2_ = M[1, 0] - M[0, 0], M[1, 1] - M[0, 1], M[1, 2] - M[0, 2]
    w0, w1, w2 = M[2, 0] - M[0, 0], M[2, 1] - M[0, 1], M[2, 2] - M[0, 2]
    z0, z1, z2 = e1_ * w2 - e2_ * w1, e2_ * w0 - e0 * w2, e0 * w1 - e1_ * w0
    n1 = math.sqrt(e0 * e0 + e1_ * e1_ + e2_ * e2_)
    n3 = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    if n1 == 0.0 or n3 <= 1e-12 * n1 * math.sqrt(w0 * w0 + w1 * w1 + w2 * w2):
        return False
    e0, e1_, e2_ = e0 / n1, e1_ / n1, e2_ / n1
    z0, z1, z2 = z0 / n3, z1 / n3, z2 / n3
    F[0, 0], F[1, 0], F[2, 0] = e0, e1_, e2_
    F[0, 1], F[1, 1], F[2, 1] = z1 * e2_ - z2 * e1_, z2 * e0 - z0 * e2_, z0 * e1_ - z1 * e0
    F[0, 2], F[1, 2], F[2, 2] = z0, z1, z2
    return True


@nb.njit(cache=True, nogil=True)
def p3p_batch(rays, points):
    """All P3P poses T_C_X of a batch, rays (N, 3, 3) unit in C, points (N, 3, 3) in X [m]: the
    cabletrack minimal solver (the cold start's; PoseLib's gp3p serves the generalised case).

    Grunert's formulation [1] as reviewed by Haralick et al. [2, sec. 2.1]: with the points'
    mutual distances a = |P2-P3|, b = |P1-P3|, c = |P1-P2| and the ray angles cos(alpha) = j2.j3,
    cos(beta) = j1.j3, cos(gamma) = j1.j2, the distances s_i along the rays satisfy three laws of
    cosines; with s2 = u s1, s3 = v s1 they reduce to one quartic in v [2, Eq. 9-10], whose real
    roots are found by bracketing (``_quartic_real_roots``); the pose follows from the triangle's
    frames, kept when it reproduces the triangle (1e-3 of its size). Returns R (H, 3, 3), t (H, 3),
    problem (H,) the problem of each pose; at most 4 poses a problem, in root order.

    [1] J. A. Grunert, "Das Pothenotische Problem in erweiterter Gestalt nebst Bemerkungen ueber
        seine Anwendung in der Geodaesie", Grunerts Archiv fuer Mathematik und Physik 1, 238-248, 1841.
    [2] R. M. Haralick, C.-N. Lee, K. Ottenberg, M. Noelle, "Review and analysis of solutions of the
        three point perspective pose estimation problem", IJCV 13(3), 331-356, 1994."""
    N = rays.shape[0]
    Rs = np.empty((4 * N, 3, 3))
    ts = np.empty((4 * N, 3))
    src = np.empty(4 * N, np.int64)
    roots, crit, edges = np.empty(7), np.empty(3), np.empty(5)
    Fp = np.empty((3, 3))
    Fx = np.empty((3, 3))
    X = np.empty((3, 3))
    R = np.empty((3, 3))
    t = np.empty(3)
    H = 0
    for k in range(N):
        j, P = rays[k], points[k]
        a2 = (P[1, 0] - P[2, 0]) ** 2 + (P[1, 1] - P[2, 1]) ** 2 + (P[1, 2] - P[2, 2]) ** 2
        b2 = (P[0, 0] - P[2, 0]) ** 2 + (P[0, 1] - P[2, 1]) ** 2 + (P[0, 2] - P[2, 2]) ** 2
        c2 = (P[0, 0] - P[1, 0]) ** 2 + (P[0, 1] - P[1, 1]) ** 2 + (P[0, 2] - P[1, 2]) ** 2
        if not b2 > 0 or not _frame(P, Fp):
            continue
        ca = j[1, 0] * j[2, 0] + j[1, 1] * j[2, 1] + j[1, 2] * j[2, 2]
        cb = j[0, 0] * j[2, 0] + j[0, 1] * j[2, 1] + j[0, 2] * j[2, 2]
        cg = j[0, 0] * j[1, 0] + j[0, 1] * j[1, 1] + j[0, 2] * j[1, 2]
        q = (a2 - c2) / b2
        p = (a2 + c2) / b2
        # [Haralick et al. 1994], Eq. 10
        A4 = (q - 1) ** 2 - 4 * c2 / b2 * ca ** 2
        A3 = 4 * (q * (1 - q) * cb - (1 - p) * ca * cg + 2 * c2 / b2 * ca ** 2 * cb)
        A2 = 2 * (q ** 2 - 1 + 2 * q ** 2 * cb ** 2 + 2 * (b2 - c2) / b2 * ca ** 2 - 4 * p * ca * cb * cg
                  + 2 * (b2 - a2) / b2 * cg ** 2)
        A1 = 4 * (-q * (1 + q) * cb + 2 * a2 / b2 * cg ** 2 * cb - (1 - p) * ca * cg)
        A0 = (1 + q) ** 2 - 4 * a2 / b2 * cg ** 2
        if not (abs(A4) > 1e-14 and np.isfinite(A4 + A3 + A2 + A1 + A0)):
            continue
        nr = _quartic_real_roots(A4, A3, A2, A1, A0, roots, crit, edges)
        tol = 1e-3 * math.sqrt(b2)
        cp0 = (P[0, 0] + P[1, 0] + P[2, 0]) / 3.0
        cp1 = (P[0, 1] + P[1, 1] + P[2, 1]) / 3.0
        cp2 = (P[0, 2] + P[1, 2] + P[2, 2]) / 3.0
        found = 0
        for r in range(nr):
            if found == 4:
                break
            v = roots[r]
            for _ in range(2):  # Newton polish on the quartic itself
                f = _quartic(v, A4, A3, A2, A1, A0)
                df = ((4 * A4 * v + 3 * A3) * v + 2 * A2) * v + A1
                if abs(df) > 1e-14:
                    v -= f / df
            den = 1 + v * v - 2 * v * cb
            if not den > 0:
                continue
            s1 = math.sqrt(b2 / den)
            u0den = 2 * (cg - v * ca)
            # u from the formula, or where it is 0/0 from the c-equation: the candidate that fits
            # the a-equation best
            disc = math.sqrt(max(cg * cg - 1 + c2 / (s1 * s1), 0.0))
            u, best_r = np.nan, np.inf
            for ci in range(3):
                if ci == 0:
                    if u0den == 0.0:
                        continue
                    uc = ((-1 + q) * v * v - 2 * q * cb * v + 1 + q) / u0den
                else:
                    uc = cg + disc if ci == 1 else cg - disc
                res = abs(s1 * s1 * (uc * uc + v * v - 2 * uc * v * ca) - a2)
                if res < best_r:
                    u, best_r = uc, res
            s2, s3 = u * s1, v * s1
            if not (np.isfinite(s1) and np.isfinite(u) and s1 > 0 and s2 > 0 and s3 > 0):
                continue
            for i in range(3):
                X[0, i], X[1, i], X[2, i] = s1 * j[0, i], s2 * j[1, i], s3 * j[2, i]
            if not _frame(X, Fx):
                continue
            # R = Fx Fp^T maps the triangle's frame in X onto its frame in C; t joins the centroids
            for a in range(3):
                for b in range(3):
                    R[a, b] = Fx[a, 0] * Fp[b, 0] + Fx[a, 1] * Fp[b, 1] + Fx[a, 2] * Fp[b, 2]
            for a in range(3):
                t[a] = ((X[0, a] + X[1, a] + X[2, a]) / 3.0 - R[a, 0] * cp0 - R[a, 1] * cp1 - R[a, 2] * cp2)
            worst = 0.0
            for i in range(3):
                e2 = 0.0
                for a in range(3):
                    e = R[a, 0] * P[i, 0] + R[a, 1] * P[i, 1] + R[a, 2] * P[i, 2] + t[a] - X[i, a]
                    e2 += e * e
                worst = max(worst, e2)
            if not worst < tol * tol:
                continue
            Rs[H] = R
            ts[H] = t
            src[H] = k
            H += 1
            found += 1
    return Rs[:H], ts[:H], src[:H]


@nb.njit(cache=True, nogil=True)
def check_blobs(ci, uv, s, d, size, sigma_px):
    """``blobs.blobs_from_observations``'s checks over a frame's blobs in one pass: keep (n,) the
    finite blobs inside their camera's image (size (c, 2) [px]) with a known or no id (d >= -1),
    the sigmas (n,) with ``sigma_px`` where not finite and positive, and the counts of the blobs
    dropped as not finite, outside the image, and of an unknown id."""
    n = ci.shape[0]
    keep = np.empty(n, np.bool_)
    sig = np.empty(n)
    n_nan = n_out = n_id = 0
    for i in range(n):
        u, v = uv[i, 0], uv[i, 1]
        finite = np.isfinite(u) and np.isfinite(v)
        c = ci[i]
        inside = finite and u > -0.5 and u < size[c, 0] - 0.5 and v > -0.5 and v < size[c, 1] - 0.5
        keep[i] = inside and d[i] >= -1
        n_nan += not finite
        n_out += finite and not inside
        n_id += inside and d[i] < -1
        sig[i] = s[i] if np.isfinite(s[i]) and s[i] > 0 else sigma_px
    return keep, sig, n_nan, n_out, n_id

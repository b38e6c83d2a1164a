"""The LED layout's own symmetry: rotations that map the LEDs onto themselves, and near-symmetric proxies.

Two regular rings of 8 offset half a step (mosaic-30m's first layout) are symmetric under 45 degree
turns about the receiver axis and under half turns that swap the ends, which the LEDs alone cannot
tell apart. A layout without symmetry but near a symmetric one (the preset's irregular rings of 16)
takes its cold-start hypotheses from that regular proxy (``regular_proxy``). ``covisible_triples``
lists the LED triples one camera can see together (their emission cones overlap).
"""

from __future__ import annotations

import math

import numpy as np

from cabletrack.pose.layout import LedLayout



def symmetry_rotations(layout: LedLayout, tol_m: float = 1e-3) -> np.ndarray:
    """Rotations S (k, 3, 3) about the layout's centroid that map the LEDs (positions and
    directions) onto themselves: poses ``R`` and ``R @ S`` give the same set of world LEDs.

    Always contains the identity first. Two regular rings of 8 LEDs, offset half a step, are
    symmetric under 16 such rotations (8 turns about the axis and 8 half turns that swap the two
    ends): from the LEDs alone the spin is known modulo 45 degrees and the axis up to its sign.
    """
    P, Dd = layout.positions_m, layout.directions
    c = P.mean(axis=0)
    Q = P - c
    i0 = int(np.argmax(np.linalg.norm(Q, axis=1)))
    cr = np.linalg.norm(np.cross(Q[i0], Q), axis=1)
    i1 = int(np.argmax(cr))
    rots = [np.eye(3)]
    if cr[i1] < 1e-9:
        return np.array(rots)
    d01 = np.linalg.norm(Q[i0] - Q[i1])
    nq = np.linalg.norm(Q, axis=1)
    for a in range(len(P)):
        if abs(nq[a] - nq[i0]) > tol_m:
            continue
        for b in range(len(P)):
            if b == a or abs(nq[b] - nq[i1]) > tol_m or abs(np.linalg.norm(Q[a] - Q[b]) - d01) > tol_m:
                continue
            # rotation taking (Q[i0], Q[i1]) to (Q[a], Q[b]) through orthonormal frames
            def frame(u, v):
                e1 = u / np.linalg.norm(u)
                e3 = np.cross(u, v)
                e3 /= np.linalg.norm(e3)
                return np.column_stack([e1, np.cross(e3, e1), e3])
            S = frame(Q[a], Q[b]) @ frame(Q[i0], Q[i1]).T
            QS, DS = Q @ S.T, Dd @ S.T
            dist = np.linalg.norm(QS[:, None] - Q[None], axis=-1) + np.linalg.norm(DS[:, None] - Dd[None], axis=-1)
            if np.all(dist.min(axis=1) < tol_m) and not any(np.allclose(S, r, atol=1e-6) for r in rots):
                rots.append(S)
    return np.array(rots)


def _orbit_representatives(layout: LedLayout, rots: np.ndarray) -> list[int]:
    P = layout.positions_m
    seen, reps = set(), []
    for i in range(len(P)):
        if i in seen:
            continue
        reps.append(i)
        for Rz in rots:
            j = int(np.argmin(np.linalg.norm(P - Rz @ P[i], axis=1)))
            seen.add(j)
    return reps


def regular_proxy(layout: LedLayout, max_offset_rad: float = math.radians(6.0), tol_m: float = 1e-3):
    """The symmetric layout nearest an irregular one, for the cold start's hypotheses.

    LEDs on rings (same height and radius within ``tol_m``, n >= 3 per ring) whose angles are at
    most ``max_offset_rad`` (and less than a quarter step) off a regular n-gon are moved onto it
    (positions and directions turned about z_R); the ids stay. Returns (proxy LedLayout, its
    symmetry rotations) when the proxy has more symmetry than the layout, else None. An irregular
    spacing thus fixes the spin without multiplying the cold start's P3P hypotheses by the
    symmetry order: hypotheses come from the proxy (modulo its symmetry), and the verification
    picks the equivalent that the real layout explains.
    """
    P, Dd = layout.positions_m, layout.directions
    if len(P) < 6:
        return None
    r = np.hypot(P[:, 0], P[:, 1])
    th = np.arctan2(P[:, 1], P[:, 0])
    Pp, Dp = P.copy(), Dd.copy()
    used = np.zeros(len(P), bool)
    for i in range(len(P)):
        if used[i]:
            continue
        ring = np.flatnonzero((np.abs(P[:, 2] - P[i, 2]) < tol_m) & (np.abs(r - r[i]) < tol_m) & ~used)
        used[ring] = True
        n = len(ring)
        if n < 3 or r[i] < 10 * tol_m:
            return None
        ring = ring[np.argsort(th[ring])]
        step = 2 * math.pi / n
        phase = np.angle(np.mean(np.exp(1j * (th[ring] - step * np.arange(n)))))
        target = phase + step * np.arange(n)
        d = np.angle(np.exp(1j * (target - th[ring])))
        if np.max(np.abs(d)) > min(max_offset_rad, step / 4):
            return None
        c, s_ = np.cos(d), np.sin(d)
        Rz = np.zeros((n, 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s_, s_, c, 1.0
        Pp[ring] = np.einsum("nij,nj->ni", Rz, P[ring])
        Dp[ring] = np.einsum("nij,nj->ni", Rz, Dd[ring])
    proxy = LedLayout(Pp, Dp, layout.half_angle_rad, layout.ids, layout.body_radius_m, layout.body_half_length_m)
    rots = symmetry_rotations(proxy)
    if len(rots) <= len(symmetry_rotations(layout, tol_m)):
        return None
    return proxy, rots


_SYM_CACHE: dict = {}


def _symmetries(layout: LedLayout):
    """(symmetry rotations, hypothesis layout, its rotations) of a layout, cached by its LEDs: the
    layout itself, or its ``regular_proxy`` when the layout has no symmetry of its own."""
    key = (layout.positions_m.tobytes(), layout.directions.tobytes(), layout.half_angle_rad.tobytes(),
           float(layout.body_radius_m), float(layout.body_half_length_m))
    if key not in _SYM_CACHE:
        rots = symmetry_rotations(layout)
        hyp, hrots = layout, rots
        if len(rots) == 1 and (px := regular_proxy(layout)) is not None:
            hyp, hrots = px
        if len(_SYM_CACHE) > 16:
            _SYM_CACHE.clear()
        _SYM_CACHE[key] = (rots, hyp, hrots)
    return _SYM_CACHE[key]


def search_triples(hyp: LedLayout, hrots: np.ndarray):
    """(orbit representatives, ``covisible_triples`` from them) of a hypothesis layout, cached on
    it (the cold start asks once a frame; a Python loop over the LEDs, a few ms)."""
    hit = hyp.__dict__.get("_search_triples")
    if hit is not None and hit[0] is hyp.positions_m and hit[1] is hyp.directions and hit[2] is hrots:
        return hit[3], hit[4]
    reps = _orbit_representatives(hyp, hrots)
    triples = covisible_triples(hyp, reps)
    hyp.__dict__["_search_triples"] = (hyp.positions_m, hyp.directions, hrots, reps, triples)
    return reps, triples


def _equivalents(T0, rots, c):
    """Poses (k, 4, 4) T0 with R @ S (S in rots), the centroid c [m] of the LEDs kept in place."""
    out = np.repeat(np.asarray(T0, float)[None], len(rots), axis=0)
    R = T0[:3, :3]
    out[:, :3, :3] = R @ rots
    out[:, :3, 3] = T0[:3, 3] + R @ c - np.einsum("kij,j->ki", out[:, :3, :3], c)
    return out


def covisible_triples(layout: LedLayout, representatives: list[int] | None = None) -> np.ndarray:
    """Ordered LED triples (k, 3) that one camera can see together (pairwise cone overlap).

    With ``representatives`` the first LED is one of them (the rest of an orbit is covered by the
    layout's symmetry).
    """
    Dd = layout.directions
    ha = layout.half_angle_rad
    ang = np.arccos(np.clip(Dd @ Dd.T, -1, 1))
    co = ang <= ha[:, None] + ha[None, :]
    m = len(Dd)
    firsts = range(m) if representatives is None else representatives
    out = []
    for i in firsts:
        for j in range(m):
            if j == i or not co[i, j]:
                continue
            for k in range(m):
                if k in (i, j) or not (co[i, k] and co[j, k]):
                    continue
                out.append((i, j, k))
    return np.array(out, int).reshape(-1, 3)

"""Which blob is which LED: tracking from a prior pose, and a cold start without one.

Tracking: predict the visible LEDs of every camera from the prior pose, gate blob-to-LED distances,
and assign by an optimal assignment per camera (``scipy.optimize.linear_sum_assignment``, the
Hungarian method [1]); a pair whose runner-up (another blob for the LED or another LED for the blob)
is nearly as close is dropped as ambiguous. The solve then runs and the assignment is repeated
from the solved pose with a tight gate.

Cold start: per camera with at least three blobs, minimal P3P hypotheses (``cabletrack.pose.p3p``)
for triples of blobs against triples of LEDs that one camera can see together (their emission cones
overlap), modulo the layout's own symmetry (rotations about the receiver axis that map the LEDs onto
themselves; two regular rings of 8 offset half a step, mosaic-30m's first layout, are symmetric
under 45 degree turns and under half turns that swap the ends, which the LEDs alone cannot tell
apart). A layout without symmetry but near a symmetric one (the preset's irregular rings of 16)
takes its hypotheses from that regular proxy, modulo the proxy's symmetry, and the verification
picks the equivalent that the real LEDs explain (``regular_proxy``). Cameras with few blobs are tried first
(fewer triples, fewer spurious ones). Each hypothesis is scored by the blobs it explains over all
cameras, the best few are verified by tracking and solving, and the first valid solve that
explains enough blobs wins. A wrong hypothesis fails the solve's chi-square test. Among the
symmetric equivalents the one nearest a rough reference rotation is returned, or without one the
one whose axis points up (the sun is above the horizon).

References
----------
[1] H. W. Kuhn, "The Hungarian method for the assignment problem", Naval Research Logistics
    Quarterly 2, 83-97, 1955; D. F. Crouse, "On implementing 2D rectangular assignment algorithms",
    IEEE Trans. Aerospace and Electronic Systems 52(4), 1679-1696, 2016 (scipy's algorithm).
"""

from __future__ import annotations

import copy
import itertools
import logging
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from cabletrack.camera.models import camera_set
from cabletrack.geometry.transforms import invert, skew
from cabletrack.pose.p3p import p3p
from cabletrack.exchange.observations import Observations
from cabletrack.pose.layout import LedLayout
from cabletrack.pose.visibility import visible_leds
from cabletrack.pose.solve import PoseResult, SolveInfo, solve_pose

log = logging.getLogger(__name__)


@dataclass
class Blobs:
    """The valid blobs of one frame, flattened over cameras (after input checks)."""

    camera_index: np.ndarray        # (n,) int
    uv: np.ndarray                  # (n, 2) [px]
    sigma_px: np.ndarray            # (n,) [px]
    ids: np.ndarray                 # (n,) int, the LED's row in the layout, -1 unknown
    rejected: dict = field(default_factory=dict)   # reason -> count

    def of_camera(self, c: int) -> np.ndarray:
        return np.flatnonzero(self.camera_index == c)


def blobs_from_observations(cameras: Sequence, observations: Observations, sigma_px: float,
                            layout: LedLayout) -> Blobs:
    """Check a frame's blobs against the cameras and flatten them, ids as rows of ``layout``.

    Unknown camera names raise ``ValueError``; NaN blobs and blobs outside the image are dropped and
    counted in ``rejected`` (they cannot be LEDs), as are blobs whose id is not in the layout.
    """
    names = {c.name: i for i, c in enumerate(cameras)}
    unknown = sorted(set(observations.uv) - set(names))
    if unknown:
        raise ValueError(f"unknown camera name(s) {unknown} in the observations; the cameras are {sorted(names)}")
    ci, uvs, sig, ids = [], [], [], []
    rejected: dict[str, int] = {}
    for name, uv in observations.uv.items():
        c = names[name]
        cam = cameras[c]
        uv = np.asarray(uv, float).reshape(-1, 2)
        s = np.asarray(observations.sigma_px.get(name, np.full(len(uv), np.nan)), float).reshape(-1)
        s = np.where(np.isfinite(s) & (s > 0), s, sigma_px)
        d = layout.row_of(observations.ids[name]) if name in observations.ids else np.full(len(uv), -1)
        if len(s) != len(uv) or len(d) != len(uv):
            raise ValueError(f"camera {name!r}: sigma_px/ids must have one entry per blob ({len(uv)})")
        finite = np.all(np.isfinite(uv), axis=1)
        inside = finite & (uv[:, 0] > -0.5) & (uv[:, 0] < cam.width - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < cam.height - 0.5)
        badid = d < -1
        for reason, m in (("not finite", ~finite), ("outside the image", finite & ~inside), ("unknown LED id", inside & badid)):
            if m.any():
                rejected[reason] = rejected.get(reason, 0) + int(m.sum())
        keep = inside & ~badid
        ci.append(np.full(int(keep.sum()), c))
        uvs.append(uv[keep])
        sig.append(s[keep])
        ids.append(d[keep])
    if not ci:
        return Blobs(np.zeros(0, int), np.zeros((0, 2)), np.zeros(0), np.zeros(0, int), rejected)
    return Blobs(np.concatenate(ci).astype(int), np.vstack(uvs), np.concatenate(sig), np.concatenate(ids), rejected)


def _common_shift(diff, gate_px: float, align_px: float) -> np.ndarray:
    """The 2D shift (2,) [px] among the blob-minus-prediction vectors ``diff`` (b, l, 2) within
    ``gate_px`` that the most other vectors lie within ``align_px`` of (mean of those, ties to the
    smaller shift); zero when no shift explains more pairs than none does."""
    v = diff.reshape(-1, 2)
    v = v[np.linalg.norm(v, axis=1) <= gate_px]
    if len(v) < 2:
        return np.zeros(2)
    near = np.linalg.norm(v[:, None, :] - v[None, :, :], axis=-1) < align_px
    count = near.sum(axis=1) - 1e-6 * np.linalg.norm(v, axis=1)
    k = int(np.argmax(count))
    n0 = int(np.sum(np.linalg.norm(v, axis=1) < align_px))
    if near[k].sum() <= n0:
        return np.zeros(2)
    return v[near[k]].mean(axis=0)


def associate(cameras: Sequence, layout: LedLayout, T_W_R, blobs: Blobs, *, gate_px: float,
              ambiguity_ratio: float = 1.5, ambiguity_margin_px: float = 2.0,
              cone_margin_rad: float = math.radians(5.0), centres_W=None, align_px: float = 0.0):
    """Blob-to-LED assignment from a pose, per camera (optimal assignment, gated, ambiguity check).

    A pair at distance d whose runner-up is nearer than ``ambiguity_ratio * d + ambiguity_margin_px``
    is dropped as ambiguous, unless that would leave fewer than 4 pairs in all (then all pairs are
    kept: the robust solve, its residual test and the consistency check judge them).
    ``align_px`` > 0: the predictions of each camera are first shifted by the image translation that
    brings the most blob-LED pairs within ``align_px`` [px] of each other (a prior off by some cm
    moves all of a camera's LEDs alike; LEDs 10 px apart would otherwise be assigned to their
    neighbours).
    Returns (blob_index (k,), led_index (k,), n_ambiguous).
    """
    lay = LedLayout(layout.positions_m, layout.directions, layout.half_angle_rad + cone_margin_rad,
                    layout.ids, layout.body_radius_m, layout.body_half_length_m)
    uv_pred, vis = visible_leds(cameras, lay, T_W_R, centres_W=centres_W)
    bi, li, oks, n_amb = [], [], [], 0
    BIG = 1e6
    for c in np.unique(blobs.camera_index):
        idx = blobs.of_camera(c)
        leds = np.flatnonzero(vis[c])
        if len(leds) == 0 or len(idx) == 0:
            continue
        diff = blobs.uv[idx][:, None, :] - uv_pred[c, leds][None, :, :]                         # (b, l, 2)
        if align_px > 0:
            diff = diff - _common_shift(diff, gate_px, align_px)
        D = np.linalg.norm(diff, axis=-1)                                                          # (b, l)
        C = np.where(D <= gate_px, D, BIG)
        rows, cols = linear_sum_assignment(C)
        d = D[rows, cols]
        keep = d <= gate_px
        rows, cols, d = rows[keep], cols[keep], d[keep]
        if len(rows) == 0:
            continue
        # runner-up: the nearest other blob for the LED, or the nearest other LED for the blob
        Dr = D[rows].copy()
        Dr[np.arange(len(rows)), cols] = np.inf
        Dc = D[:, cols].copy()
        Dc[rows, np.arange(len(rows))] = np.inf
        other = np.minimum(Dr.min(axis=1), Dc.min(axis=0))
        ok = other >= ambiguity_ratio * d + ambiguity_margin_px
        n_amb += int((~ok).sum())
        bi.append(idx[rows])
        li.append(leds[cols])
        oks.append(ok)
    if not bi:
        return np.zeros(0, int), np.zeros(0, int), n_amb
    bi, li, ok = np.concatenate(bi).astype(int), np.concatenate(li).astype(int), np.concatenate(oks)
    if ok.sum() >= 4:
        return bi[ok], li[ok], n_amb
    return bi, li, n_amb


def track(cameras: Sequence, layout: LedLayout, blobs: Blobs, T_W_R_prior, *, gate_px: float = 20.0,
          refine_gate_px: float = 4.0, consistency_gate_px: float = 60.0, min_match_fraction: float = 0.6,
          centres_W=None, align_px: float = 2.0, _retry: bool = True,
          **solve_kwargs) -> tuple[PoseResult, SolveInfo, dict]:
    """Identify from a prior pose and solve; then re-identify from the solution and solve again.

    A valid solve is then checked for consistency (``unexplained_blobs``): when 3 or more, and at
    least a fifth of the inliers, of the unused blobs sit near predicted LEDs that the pose leaves
    unexplained, or when fewer than ``min_match_fraction`` of the LEDs it predicts visible (in the
    cameras that reported blobs) are seen, the result is invalid ("inconsistent identification");
    tracking then starts once more from that partial fit (nearer than the prior, when the prior was
    too far off for the gate) and keeps the new result if it is valid. The wide-gate assignments
    first align each camera's predictions to its blobs (``associate``'s ``align_px`` [px]).
    """
    T = np.asarray(T_W_R_prior, float)
    res = info = stats = None
    prev = None
    # gates: wide from the prior; wide again from an invalid first solve (a prior far off); then
    # tight from the solution, to confirm (or correct) the assignment
    gates = [gate_px, refine_gate_px]
    k = 0
    while k < len(gates):
        gate = gates[k]
        b, l, amb = associate(cameras, layout, T, blobs, gate_px=gate, centres_W=centres_W,
                              align_px=align_px if gate > refine_gate_px else 0.0)
        st = {"assigned": int(len(b)), "ambiguous": int(amb), "gate_px": gate}
        key = (tuple(b), tuple(l))
        if key == prev:
            break  # the assignment is confirmed: the solve is already done
        prev = key
        r, i = solve_pose(cameras, layout.positions_m, blobs.camera_index[b], l, blobs.uv[b],
                          blobs.sigma_px[b], T, **solve_kwargs)
        r.blob_index = b
        finite = bool(np.all(np.isfinite(r.T_W_R)))
        if res is None:
            res, info, stats = r, i, st
            if not r.valid and finite and len(gates) == 2:
                gates.insert(1, gate_px)
        elif r.valid or (not res.valid and not r.reason.startswith("too few LEDs")):
            # a later pass replaces a valid result only by a valid one, and an invalid one only by a
            # more telling reason than "too few LEDs" (the gate lost the blobs)
            res, info, stats = r, i, st
        if not finite:
            break
        T = r.T_W_R
        k += 1
    if res.valid:
        n_un, n_pred = unexplained_blobs(cameras, layout, blobs, res, gate_px=consistency_gate_px, centres_W=centres_W)
        stats["unexplained"] = n_un
        stats["match_fraction"] = float(res.inlier.sum() / max(n_pred, 1))
        if n_un >= max(3, 0.2 * res.inlier.sum()):
            res.valid = False
            res.reason = (f"inconsistent identification: {n_un} blobs lie near predicted LEDs that the pose "
                          f"does not explain (a partial fit)")
        elif res.inlier.sum() < min_match_fraction * n_pred and np.any(layout.half_angle_rad < math.pi / 2):
            # (only when the layout's emission cones say which LEDs a camera can see)
            res.valid = False
            res.reason = (f"inconsistent identification: only {int(res.inlier.sum())} of the {n_pred} LEDs the pose "
                          f"predicts visible are seen (a partial fit)")
        if not res.valid and _retry:
            r2 = track(cameras, layout, blobs, res.T_W_R, gate_px=gate_px, refine_gate_px=refine_gate_px,
                       consistency_gate_px=consistency_gate_px, min_match_fraction=min_match_fraction,
                       centres_W=centres_W, _retry=False, **solve_kwargs)
            if r2[0].valid:
                return r2
    return res, info, stats


def unexplained_blobs(cameras: Sequence, layout: LedLayout, blobs: Blobs, res: PoseResult, *,
                      gate_px: float = 60.0, centres_W=None) -> tuple[int, int]:
    """How many unused blobs lie within ``gate_px`` of a predicted visible LED that no inlier
    explains, one blob per LED (optimal assignment per camera); and how many LEDs are predicted
    visible in the cameras that reported blobs.

    A pose that fits part of the LEDs (one ring's circle has a two-fold ambiguity of its tilt) and
    leaves the other ring's blobs unexplained passes the residual test but not this one.
    """
    uv_pred, vis = visible_leds(cameras, layout, res.T_W_R, centres_W=centres_W)
    used_b = np.zeros(len(blobs.uv), bool)
    used = set()
    if res.blob_index is not None and len(res.blob_index):
        # assigned blobs count as explained, outliers too (their residual is within the gate; a
        # calibration error or a blend makes them, not a partial fit)
        bi = res.blob_index
        used_b[bi] = True
        used = set(zip(blobs.camera_index[bi].tolist(), res.led_index.tolist()))
    n = 0
    n_pred = 0
    for c in np.unique(blobs.camera_index):
        n_pred += int(vis[c].sum())
        idx = np.flatnonzero((blobs.camera_index == c) & ~used_b)
        leds = [l for l in np.flatnonzero(vis[c]) if (int(c), int(l)) not in used]
        if len(idx) == 0 or len(leds) == 0:
            continue
        D = np.linalg.norm(blobs.uv[idx][:, None, :] - uv_pred[c, leds][None, :, :], axis=-1)
        r, k = linear_sum_assignment(np.where(D <= gate_px, D, 1e6))
        n += int(np.sum(D[r, k] <= gate_px))
    return n, n_pred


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


def _score_all_cameras(cameras, layout: LedLayout, blobs: Blobs, R, t, inlier_px, cone_margin_rad, soft=False):
    """Blobs explained by each hypothesis pose R_W_R (H, 3, 3), t (H, 3) over all cameras: (H,) counts.

    In every camera a blob counts once and an LED once (the smaller of the two one-sided counts);
    LEDs facing away from a camera (beyond the cone plus margin) or outside its image do not count.
    ``soft``: each predicted LED counts 1 - (d / inlier_px)^2 for its nearest blob at d < inlier_px
    [px] instead (float counts; tells apart poses whose LEDs are all within the gate).
    """

    proj = camera_set(cameras)
    P, Dd = layout.positions_m, layout.directions
    pW = np.einsum("hij,mj->hmi", R, P) + t[:, None, :]                      # (H, m, 3)
    dW = np.einsum("hij,mj->hmi", R, Dd)
    cos_lim = np.cos(layout.half_angle_rad + cone_margin_rad)[None]
    count = np.zeros(len(R), float if soft else int)
    for c in np.unique(blobs.camera_index):
        uvb = blobs.uv[blobs.of_camera(c)]
        to_cam = proj.centres_W[c] - pW
        cosang = np.sum(dW * to_cam, axis=-1) / np.maximum(np.linalg.norm(to_cam, axis=-1), 1e-12)
        uv, valid = proj.project(np.full(pW.shape[0] * pW.shape[1], c), pW.reshape(-1, 3), within_image=True)
        vis = valid.reshape(pW.shape[:2]) & (cosang >= cos_lim)
        uv = np.where(vis[..., None], uv.reshape(pW.shape[:2] + (2,)), 1e9)
        dist = np.linalg.norm(uv[:, :, None, :] - uvb[None, None, :, :], axis=-1)              # (H, m, b)
        if soft:
            count += np.sum(np.clip(1.0 - (dist.min(axis=2) / inlier_px) ** 2, 0.0, None), axis=1)
            continue
        near = dist < inlier_px
        count += np.minimum(near.any(axis=1).sum(axis=1), near.any(axis=2).sum(axis=1))
    return count


def _verification_starts(cameras, layout, hyp, hrots, blobs, T0, inlier_px, centres, solve_kwargs, keep: int = 2,
                         proxy_sigma_px: float = 4.0, strict: bool = True) -> list:
    """Poses (4, 4) to verify a hypothesis T0 from by tracking with the layout.

    T0 itself when it came from the layout. From a proxy (``regular_proxy``): T0 is first tracked
    with the proxy, the blobs' sigmas raised to ``proxy_sigma_px`` [px] (the proxy's LEDs are off
    by the irregular offsets), which fixes the pose modulo the proxy's symmetry; then the ``keep``
    equivalents T @ S (S in ``hrots``) that the real layout's LEDs explain best (soft score within
    2 ``inlier_px``). None when the proxy track fails (a wrong hypothesis), unless not ``strict``
    (few blobs, where a partial fit is normal): then from the proxy track's pose, or T0.
    """
    if hyp is layout:
        return [T0]
    pb = Blobs(blobs.camera_index, blobs.uv, np.maximum(blobs.sigma_px, proxy_sigma_px), blobs.ids)
    rp, _, _ = track(cameras, hyp, pb, T0, gate_px=15.0, refine_gate_px=3 * proxy_sigma_px, centres_W=centres,
                     **solve_kwargs)
    finite = bool(np.all(np.isfinite(rp.T_W_R)))
    if not rp.valid and (strict or not finite):
        if strict:
            return []
    E = _equivalents(rp.T_W_R if finite else T0, hrots, hyp.positions_m.mean(axis=0))
    sc = _score_all_cameras(cameras, layout, blobs, E[:, :3, :3], E[:, :3, 3], 2 * inlier_px, math.radians(5.0),
                            soft=True)
    return list(E[np.argsort(-sc, kind="stable")[:keep]])


def cold_start(cameras: Sequence, layout: LedLayout, blobs: Blobs, *, max_cameras: int = 8,
               max_blobs_per_camera: int = 14, top_hypotheses: int = 8, inlier_px: float = 4.0,
               max_scored: int = 512, max_batch: int = 4096,
               spin_reference=None, centres_W=None, **solve_kwargs) -> tuple[PoseResult, SolveInfo, dict]:
    """Identify and solve without a prior pose (see the module docstring).

    ``spin_reference``: an optional rough rotation R_W_R (3, 3) (e.g. from the cable robot's
    kinematics) used to choose among the poses that the layout's symmetry makes indistinguishable.
    Returns (PoseResult, SolveInfo, stats) with stats["hypotheses"], stats["symmetry_order"].
    """
    rots, hyp, hrots = _symmetries(layout)
    reps = _orbit_representatives(hyp, hrots)
    triples = covisible_triples(hyp, reps)
    P = hyp.positions_m
    counts = np.bincount(blobs.camera_index, minlength=len(cameras))
    # cameras with few blobs first: fewer triples, and fewer of them spurious
    order = [int(c) for c in np.argsort(counts, kind="stable") if counts[c] >= 3][:max_cameras]
    stats = {"hypotheses": 0, "symmetry_order": int(len(rots)), "cameras_tried": 0,
             "hypothesis_symmetry_order": int(len(hrots))}
    best = None
    centres = camera_set(cameras).centres_W if centres_W is None else centres_W
    need = min(10, 0.5 * len(blobs.uv))
    done = False
    for c in order:
        cam = cameras[c]
        idx = blobs.of_camera(c)[:max_blobs_per_camera]
        rays, ok = cam.unproject(blobs.uv[idx])[:2]
        idx, rays = idx[ok], rays[ok]
        if len(idx) < 3:
            continue
        stats["cameras_tried"] += 1
        btr_all = np.array(list(itertools.combinations(range(len(idx)), 3)), int)       # (nb, 3)
        nt = len(triples)
        # blob triples in batches of about max_batch hypotheses, spread over the blobs (a fixed
        # shuffle): a batch with one triple of true LEDs is usually enough, so the next is not needed
        if len(btr_all) * nt > max_batch:
            btr_all = btr_all[np.random.default_rng(0).permutation(len(btr_all))]
        per = max(1, max_batch // max(nt, 1))
        T_W_C = invert(np.asarray(cam.T_C_W, float))
        gate = inlier_px if hyp is layout else 2 * inlier_px
        seen_T = []
        for b0 in range(0, len(btr_all), per):
            btr = btr_all[b0:b0 + per]
            nb = len(btr)
            bt = np.repeat(btr, nt, axis=0)
            lt = np.tile(triples, (nb, 1))
            Rs, ts, oks = p3p(rays[bt], P[lt])
            Rs, ts = Rs[oks], ts[oks]
            stats["hypotheses"] += int(len(Rs))
            if len(Rs) == 0:
                continue
            RW = np.einsum("ij,hjk->hik", T_W_C[:3, :3], Rs)
            tW = ts @ T_W_C[:3, :3].T + T_W_C[:3, 3]
            if len(RW) > max_scored:
                # first the blobs of this camera only (a right hypothesis explains most of them), then
                # the best max_scored over all cameras
                ic = blobs.of_camera(c)
                own_blobs = Blobs(blobs.camera_index[ic], blobs.uv[ic], blobs.sigma_px[ic], blobs.ids[ic])
                own = np.concatenate([_score_all_cameras(cameras, hyp, own_blobs, RW[s:s + 4096], tW[s:s + 4096],
                                                         gate, math.radians(5.0)) for s in range(0, len(RW), 4096)])
                sel = np.argsort(-own, kind="stable")[:max_scored]
                RW, tW = RW[sel], tW[sel]
            score = np.concatenate([_score_all_cameras(cameras, hyp, blobs, RW[s:s + 1024], tW[s:s + 1024], gate,
                                                       math.radians(5.0)) for s in range(0, len(RW), 1024)])
            cand = np.argsort(-score, kind="stable")
            tried = 0
            for h in cand:
                if score[h] < 4 or tried >= top_hypotheses:
                    break
                T0 = np.eye(4)
                T0[:3, :3], T0[:3, 3] = RW[h], tW[h]
                if any(np.linalg.norm(T0[:3, 3] - s_[:3, 3]) < 0.05 and np.linalg.norm(T0[:3, :3] - s_[:3, :3]) < 0.02
                       for s_ in seen_T):
                    continue
                seen_T.append(T0)
                tried += 1
                for T1 in _verification_starts(cameras, layout, hyp, hrots, blobs, T0, inlier_px, centres, solve_kwargs):
                    res, info, st = track(cameras, layout, blobs, T1, gate_px=15.0, centres_W=centres, **solve_kwargs)
                    key = (res.valid, int(res.inlier.sum()), -res.chi2 if np.isfinite(res.chi2) else -np.inf)
                    if best is None or key > best[0]:
                        best = (key, res, info, st)
                    if res.valid and key[1] >= need and st.get("match_fraction", 0) >= 0.7:
                        done = True
                        break
                if done:
                    break
            if done:
                break
        if done:
            break
    if (best is None or not best[1].valid) and 4 <= len(blobs.uv) and len(np.unique(blobs.camera_index)) >= 2:
        g = _cold_start_generalised(cameras, layout, blobs, reps, rots, centres, inlier_px, top_hypotheses,
                                    solve_kwargs, hyp=hyp, hrots=hrots)
        if g is not None:
            stats["hypotheses"] += g[3].pop("hypotheses", 0)
            stats["generalised"] = True
            if best is None or g[1].valid or not best[1].valid:
                best = g
    if best is None:
        n = len(blobs.uv)
        reason = (f"too few LEDs: {n} usable blobs (need 4)" if n < 4
                  else "no identification hypothesis explains the blobs")
        return PoseResult.invalid(reason, 0), SolveInfo(stop="cold start failed"), stats
    _, res, info, st = best
    stats.update(st)
    if res.valid and len(rots) > 1:
        ref = None if spin_reference is None else np.asarray(spin_reference, float)
        res = _nearest_symmetric(cameras, layout, blobs, res, rots, ref, centres, solve_kwargs)
    n_spin = int(sum(abs(S[2, 2] - 1) < 1e-6 for S in rots))   # turns about the axis
    stats["spin_ambiguity_rad"] = 2 * math.pi / n_spin if (n_spin > 1 and spin_reference is None) else 0.0
    stats["axis_sign_from"] = "layout" if n_spin == len(rots) else ("spin_reference" if spin_reference is not None else "axis up (z_W > 0)")
    return res, info, stats


def _cold_start_generalised(cameras, layout, blobs, reps, rots, centres, inlier_px, top_hypotheses, solve_kwargs,
                            max_blobs: int = 8, hyp=None, hrots=None):
    """Cold start when no camera holds 3 usable blobs: generalised P3P (PoseLib's gp3p [Nister and
    Stewenius 2007]) over blob triples from different cameras, rays in W from the camera centres.

    With so few blobs several poses may explain them all: if two verified valid poses differ by
    more than the layout's symmetry, the result is invalid ("ambiguous identification").
    Returns (key, PoseResult, SolveInfo, stats) or None.
    """
    import poselib


    proj = camera_set(cameras)
    idx = np.arange(len(blobs.uv))[:max_blobs]
    rays_W, ok_all = [], []
    for b in idx:
        c = blobs.camera_index[b]
        r, ok = cameras[c].unproject(blobs.uv[b:b + 1])[:2]
        rays_W.append(proj.R[c].T @ r[0])
        ok_all.append(bool(ok[0]))
    idx = idx[np.array(ok_all, bool)]
    rays_W = np.array(rays_W)[np.array(ok_all, bool)]
    if len(idx) < 4:
        return None
    hyp = layout if hyp is None else hyp
    hrots = rots if hrots is None else hrots
    m = len(hyp.positions_m)
    P = hyp.positions_m
    led_triples = [(i, j, k) for i in reps for j in range(m) for k in range(m) if len({i, j, k}) == 3]
    Rs, ts = [], []
    n_h = 0
    for bt in itertools.combinations(range(len(idx)), 3):
        cams_t = blobs.camera_index[idx[list(bt)]]
        if len(set(cams_t.tolist())) == 1:
            continue  # the per-camera P3P covers these
        o = centres[cams_t]
        x = rays_W[list(bt)]
        for lt in led_triples:
            for pose in poselib.gp3p(o, x, P[list(lt)]):
                Rs.append(pose.R)
                ts.append(pose.t)
                n_h += 1
    if not Rs:
        return None
    Rs, ts = np.array(Rs), np.array(ts)
    score = np.concatenate([_score_all_cameras(cameras, hyp, blobs, Rs[s:s + 1024], ts[s:s + 1024],
                                               inlier_px if hyp is layout else 2 * inlier_px,
                                               math.radians(5.0)) for s in range(0, len(Rs), 1024)])
    cand = np.argsort(-score, kind="stable")
    results = []
    seen = []
    for h in cand:
        if score[h] < 4 or len(results) >= 4 * top_hypotheses:
            break
        T0 = np.eye(4)
        T0[:3, :3], T0[:3, 3] = Rs[h], ts[h]
        if any(np.linalg.norm(T0[:3, 3] - s_[:3, 3]) < 0.05 and np.linalg.norm(T0[:3, :3] - s_[:3, :3]) < 0.02 for s_ in seen):
            continue
        seen.append(T0)
        for T1 in _verification_starts(cameras, layout, hyp, hrots, blobs, T0, inlier_px, centres, solve_kwargs,
                                      keep=2, strict=False):
            res, info, st = track(cameras, layout, blobs, T1, gate_px=15.0, centres_W=centres, **solve_kwargs)
            results.append((res, info, st))
    valid = [r for r in results if r[0].valid]
    if not valid:
        if not results:
            return None
        # the best-scored hypothesis's reason, unless another one says more than "too few LEDs"
        r = next((r for r in results if not r[0].reason.startswith("too few LEDs")), results[0])
        return ((False, int(r[0].inlier.sum()), -np.inf), r[0], r[1], {**r[2], "hypotheses": n_h})
    top = max(int(r[0].inlier.sum()) for r in valid)
    valid = [r for r in valid if int(r[0].inlier.sum()) == top]
    c = layout.positions_m.mean(axis=0)

    def same(Ta, Tb):
        for S in rots:
            Rb = Tb[:3, :3] @ S
            tb = Tb[:3, 3] + Tb[:3, :3] @ c - Rb @ c
            if np.linalg.norm(Ta[:3, 3] - tb) < 0.02 and np.linalg.norm(Ta[:3, :3] - Rb) < 0.01:
                return True
        return False

    res, info, st = valid[0]
    if any(not same(res.T_W_R, r[0].T_W_R) for r in valid[1:]):
        res.valid = False
        res.reason = (f"ambiguous identification: {len(valid)} different poses explain the {top} blobs "
                      f"equally well")
    return ((res.valid, top, -res.chi2), res, info, {**st, "hypotheses": n_h})


def _nearest_symmetric(cameras, layout, blobs, res, rots, R_ref, centres, solve_kwargs):
    """Among the symmetric equivalents R_W_R @ S of a pose, the one nearest ``R_ref``, or without a
    reference the one whose axis points most upward (the sun is above the horizon).

    The equivalent explains the same blobs with relabelled LEDs; it is re-tracked, and if that
    fails (a residual test that the relabelling cannot change, or a layout symmetric only to the
    tolerance) it is built directly: same residuals, covariance carried over.
    """
    R = res.T_W_R[:3, :3]
    if R_ref is not None:
        score = [-np.arccos(np.clip((np.trace(R_ref.T @ R @ S) - 1) / 2, -1, 1)) for S in rots]
    else:
        score = [(R @ S)[2, 2] - 1e-9 * k for k, S in enumerate(rots)]
    k = int(np.argmax(score))
    if k == 0:
        return res
    S = rots[k]
    P = layout.positions_m
    c = P.mean(axis=0)
    T0 = res.T_W_R.copy()
    T0[:3, :3] = R @ S
    a = R @ c - R @ S @ c
    T0[:3, 3] = res.T_W_R[:3, 3] + a   # keeps the centroid in place
    res2, _, _ = track(cameras, layout, blobs, T0, gate_px=4.0, centres_W=centres, **solve_kwargs)
    if res2.valid:
        return res2
    # LED j of the new pose sits where LED i of the old one did: S (p_j - c) = p_i - c
    Q = P - c
    perm = np.argmin(np.linalg.norm((Q @ S.T)[None, :, :] - Q[:, None, :], axis=-1), axis=1)
    out = copy.copy(res)
    out.T_W_R = T0
    out.led_index = perm[res.led_index]
    # t' = t + R (c - S c): d t' = d t - [a]x d r, d r unchanged
    G = np.eye(6)
    G[3:, :3] = -skew(a)
    out.covariance = G @ res.covariance @ G.T
    return out

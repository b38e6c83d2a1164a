"""Cold start: which blob is which LED without a prior pose.

Per camera with at least three blobs, minimal P3P hypotheses (``pose.kernels.p3p_batch``) for triples
of blobs against triples of LEDs that one camera can see together, modulo the layout's own symmetry
(``cabletrack.pose.symmetry``); a layout near a symmetric one takes its hypotheses from that
regular proxy, and the verification picks the equivalent that the real LEDs explain. A bounded
RANSAC: blob triples in small batches (Grunert's P3P, compiled: ``pose.kernels.p3p_batch``), the cameras taking turns, those with the
most blobs first. Each hypothesis is scored by the blobs it explains (its own camera, then all
cameras; compiled for pinholes), the best few are verified by tracking and solving, and the
first valid solve that explains enough blobs ends the search. A wrong hypothesis fails the solve's chi-square
test. Among the symmetric equivalents the one nearest a rough reference rotation is returned, or
without one the one whose axis points up (the sun is above the horizon). When no camera sees three
LEDs, PoseLib's generalised P3P over blob triples from different cameras takes over.
"""

from __future__ import annotations

import copy
import itertools
import logging
import math
from typing import Sequence

import numpy as np

from cabletrack.camera.models import camera_set
from cabletrack.geometry.transforms import invert, skew
from cabletrack.pose.association import track
from cabletrack.pose.blobs import Blobs
from cabletrack.pose.layout import LedLayout
from cabletrack.pose.solve import PoseResult, SolveInfo
from cabletrack.pose.symmetry import _equivalents, _symmetries, search_triples

log = logging.getLogger(__name__)


def _score_all_cameras(cameras, layout: LedLayout, blobs: Blobs, R, t, inlier_px, cone_margin_rad, soft=False,
                       floor=0.0, floor_frac=0.0):
    """Blobs explained by each hypothesis pose R_W_R (H, 3, 3), t (H, 3) over all cameras: (H,) counts.

    In every camera a blob counts once and an LED once (the smaller of the two one-sided counts);
    LEDs facing away from a camera (beyond the cone plus margin) or outside its image do not count.
    ``soft``: each predicted LED counts 1 - (d / inlier_px)^2 for its nearest blob at d < inlier_px
    [px] instead (float counts; tells apart poses whose LEDs are all within the gate).
    ``floor``, ``floor_frac``: counts below max(floor, floor_frac x the best before) may be left
    partial (the compiled count stops early; still below that bar), the others are exact.
    """

    proj = camera_set(cameras)
    P, Dd = layout.positions_m, layout.directions
    pin = proj.pinhole_arrays()
    if pin is not None and len(R):
        # compiled (pose/kernels.py), the same count
        from cabletrack.pose.kernels import score_hypotheses

        order = np.argsort(blobs.camera_index, kind="stable")
        cams_u, first = np.unique(blobs.camera_index[order], return_index=True)
        boff = np.append(first, len(order)).astype(np.int64)
        cos_lim = np.ascontiguousarray(np.cos(layout.half_angle_rad + cone_margin_rad))
        out = score_hypotheses(*pin, proj.centres_W, np.ascontiguousarray(R), np.ascontiguousarray(t), P, Dd, cos_lim,
                               cams_u.astype(np.int64), boff, np.ascontiguousarray(blobs.uv[order]), float(inlier_px),
                               bool(soft), float(floor), float(floor_frac))
        return out if soft else out.astype(int)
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


def _triple_order(uv: np.ndarray, triples: np.ndarray) -> np.ndarray:
    """A stable order (k,) of blob triples (k, 3) in one image, uv (b, 2) [px]: those with fewer
    suspect blobs first, and among those the wider half of the triangles first.

    A suspect blob is far from the others (2.5 x their median distance from the median blob) or
    alone (its second nearest blob beyond twice the median of that distance): the receiver's LEDs
    lie on two rings with neighbours a few px apart, spurious blobs anywhere. Three neighbours on
    one ring make an ill-conditioned P3P. On 100 frames of the year (seed 3) the suspects and the
    wide triangles cut the hypotheses from 233k to 159k (the worst frame 10.6k to 6.0k), on the
    12-LED bench layout (60 frames) from 89k to 58k; all right, none wrong, as before.
    """
    d = np.linalg.norm(uv - np.median(uv, axis=0), axis=1)
    far = d > 2.5 * max(float(np.median(d)), 1.0)
    D = np.linalg.norm(uv[:, None] - uv[None], axis=-1)
    D[np.arange(len(uv)), np.arange(len(uv))] = np.inf
    second = np.sort(D, axis=1)[:, min(1, len(uv) - 2)]
    alone = second > 2.0 * max(float(np.median(second)), 1.0)
    a, b, c = uv[triples[:, 0]], uv[triples[:, 1]], uv[triples[:, 2]]
    area = np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    wide = area >= np.median(area)
    return np.lexsort((~wide, (far | alone)[triples].sum(axis=1)))


def _round_robin(generators, turn: int):
    """Items of the generators in turns of ``turn`` each, until all are exhausted."""
    gens = list(generators)
    while gens:
        for g in list(gens):
            for _ in range(turn):
                try:
                    yield next(g)
                except StopIteration:
                    gens.remove(g)
                    break


def _p3p_poses(rays: np.ndarray, points: np.ndarray):
    """All P3P poses T_C_X (H, 3, 3), (H, 3) [m] of a batch of problems, rays (N, 3, 3) unit in C and
    points (N, 3, 3) in X: Grunert's method compiled (``pose.kernels.p3p_batch``; one call a
    batch: calling PoseLib's solver once a problem cost 8 us of Python a problem, twice the solve)."""
    from cabletrack.pose.kernels import p3p_batch

    Rs, ts, _ = p3p_batch(np.ascontiguousarray(rays, dtype=float), np.ascontiguousarray(points, dtype=float))
    return Rs, ts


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
    rp, _ = track(cameras, hyp, pb, T0, gate_px=15.0, refine_gate_px=3 * proxy_sigma_px, centres_W=centres,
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
               max_blobs_per_camera: int = 14, top_hypotheses: int = 3, inlier_px: float = 4.0,
               top_generalised: int = 8,
               max_scored: int = 64, max_batch: int = 540, max_hypotheses: int = 60_000,
               spin_reference=None, centres_W=None, **solve_kwargs) -> tuple[PoseResult, SolveInfo, dict]:
    """Identify and solve without a prior pose (see the module docstring).

    ``spin_reference``: an optional rough rotation R_W_R (3, 3) (e.g. from the cable robot's
    kinematics) used to choose among the poses that the layout's symmetry makes indistinguishable.
    ``max_hypotheses``: the search's bound: P3P poses generated before it gives up (a frame of
    true LEDs needs a few thousand on mosaic-30m, 3.3k at most with 2 spurious blobs a camera; a
    frame of wrong blobs would otherwise be searched through, 300k hypotheses and seconds, and
    stall the service: the bound keeps it under about a second; the next frame tries again).
    Returns (PoseResult, SolveInfo); ``info.extra`` holds "hypotheses", "symmetry_order", "cameras_tried", ...
    """
    rots, hyp, hrots = _symmetries(layout)
    reps, triples = search_triples(hyp, hrots)
    P = hyp.positions_m
    counts = np.bincount(blobs.camera_index, minlength=len(cameras))
    # cameras with the most blobs first: the likeliest to hold triples of true LEDs
    order = [int(c) for c in np.argsort(-counts, kind="stable") if counts[c] >= 3][:max_cameras]
    stats = {"hypotheses": 0, "symmetry_order": int(len(rots)), "cameras_tried": 0,
             "hypothesis_symmetry_order": int(len(hrots))}
    best = None
    centres = camera_set(cameras).centres_W if centres_W is None else centres_W
    need = min(10, 0.5 * len(blobs.uv))
    nt = len(triples)

    def camera_batches(c):
        """The blob-triple batches of camera c (nothing when it has fewer than 3 usable blobs)."""
        cam = cameras[c]
        idx = blobs.of_camera(c)[:max_blobs_per_camera]
        rays, ok = cam.unproject(blobs.uv[idx])[:2]
        idx, rays = idx[ok], rays[ok]
        if len(idx) < 3:
            return
        stats["cameras_tried"] += 1
        btr_all = np.array(list(itertools.combinations(range(len(idx)), 3)), int)       # (nb, 3)
        # blob triples in batches of about max_batch hypotheses, spread over the blobs (a fixed
        # shuffle): a batch with one triple of true LEDs is usually enough, so the next is not needed
        if len(btr_all) * nt > max_batch:
            btr_all = btr_all[np.random.default_rng(0).permutation(len(btr_all))]
            btr_all = btr_all[_triple_order(blobs.uv[idx], btr_all)]
        per = max(1, max_batch // max(nt, 1))
        T_W_C = invert(np.asarray(cam.T_C_W, float))
        gate = inlier_px if hyp is layout else 2 * inlier_px
        seen_T = []
        for b0 in range(0, len(btr_all), per):
            yield c, rays, btr_all[b0:b0 + per], T_W_C, gate, seen_T

    done = False
    # round robin over the cameras, two batches a turn (most blobs first): a camera whose first
    # triples hold spurious blobs or ill-conditioned ones does not hold up the others
    for c, rays, btr, T_W_C, gate, seen_T in _round_robin([camera_batches(c) for c in order], 2):
        nb = len(btr)
        bt = np.repeat(btr, nt, axis=0)
        lt = np.tile(triples, (nb, 1))
        Rs, ts = _p3p_poses(rays[bt], P[lt])
        stats["hypotheses"] += int(len(Rs))
        if len(Rs) == 0:
            continue
        if stats["hypotheses"] > max_hypotheses:
            stats["budget_exhausted"] = True
            break
        RW = np.einsum("ij,hjk->hik", T_W_C[:3, :3], Rs)
        tW = ts @ T_W_C[:3, :3].T + T_W_C[:3, 3]
        if len(RW) > max_scored:
            # first the blobs of this camera only (a right hypothesis explains most of them), then
            # the best max_scored over all cameras (on the bench's 40 frames the one that verified
            # was at most 10th by this count: 64 of them, not 512, cut the scoring eightfold)
            ic = blobs.of_camera(c)
            own_blobs = Blobs(blobs.camera_index[ic], blobs.uv[ic], blobs.sigma_px[ic], blobs.ids[ic])
            own = np.concatenate([_score_all_cameras(cameras, hyp, own_blobs, RW[s:s + 4096], tW[s:s + 4096],
                                                     gate, math.radians(5.0)) for s in range(0, len(RW), 4096)])
            sel = np.argsort(-own, kind="stable")[:max_scored]
            RW, tW = RW[sel], tW[sel]
        # (counts below the verification's floor need not be exact: they stop early)
        score = np.concatenate([_score_all_cameras(cameras, hyp, blobs, RW[s:s + 1024], tW[s:s + 1024], gate,
                                                   math.radians(5.0), floor=4, floor_frac=0.5)
                                for s in range(0, len(RW), 1024)])
        cand = np.argsort(-score, kind="stable")
        tried = 0
        # at most top_hypotheses of a batch, and none that explains less than half what the batch's
        # best explains, are verified (a verification is a tracking and solve or three; the right
        # hypothesis, when the batch holds it, is far ahead; with 3 spurious blobs a camera the
        # 12-LED bench layout took 0.4 s median verifying 8 a batch, 40 ms verifying 3)
        floor = max(4, 0.5 * score[cand[0]]) if len(cand) else 4
        for h in cand:
            if score[h] < floor or tried >= top_hypotheses:
                break
            T0 = np.eye(4)
            T0[:3, :3], T0[:3, 3] = RW[h], tW[h]
            if any(np.linalg.norm(T0[:3, 3] - s_[:3, 3]) < 0.05 and np.linalg.norm(T0[:3, :3] - s_[:3, :3]) < 0.02
                   for s_ in seen_T):
                continue
            seen_T.append(T0)
            tried += 1
            for T1 in _verification_starts(cameras, layout, hyp, hrots, blobs, T0, inlier_px, centres, solve_kwargs):
                res, info = track(cameras, layout, blobs, T1, gate_px=15.0, centres_W=centres, **solve_kwargs)
                st = info.extra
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
    if ((best is None or not best[1].valid) and not stats.get("budget_exhausted") and 4 <= len(blobs.uv)
            and len(np.unique(blobs.camera_index)) >= 2):
        g = _cold_start_generalised(cameras, layout, blobs, reps, rots, centres, inlier_px, top_generalised,
                                    solve_kwargs, hyp=hyp, hrots=hrots)
        if g is not None:
            stats["hypotheses"] += g[3].pop("hypotheses", 0)
            stats["generalised"] = True
            if best is None or g[1].valid or not best[1].valid:
                best = g
    if best is None:
        n = len(blobs.uv)
        reason = (f"too few LEDs: {n} usable blobs (need 4)" if n < 4
                  else f"no identification hypothesis explains the blobs (search stopped at its bound of "
                       f"{max_hypotheses} hypotheses)" if stats.get("budget_exhausted")
                  else "no identification hypothesis explains the blobs")
        return PoseResult.invalid(reason, 0), SolveInfo(stop="cold start failed", extra=stats)
    _, res, info, st = best
    stats.update(st)
    if res.valid and len(rots) > 1:
        ref = None if spin_reference is None else np.asarray(spin_reference, float)
        res = _nearest_symmetric(cameras, layout, blobs, res, rots, ref, centres, solve_kwargs)
    n_spin = int(sum(abs(S[2, 2] - 1) < 1e-6 for S in rots))   # turns about the axis
    stats["spin_ambiguity_rad"] = 2 * math.pi / n_spin if (n_spin > 1 and spin_reference is None) else 0.0
    stats["axis_sign_from"] = "layout" if n_spin == len(rots) else ("spin_reference" if spin_reference is not None else "axis up (z_W > 0)")
    info.extra = stats
    return res, info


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
            res, info = track(cameras, layout, blobs, T1, gate_px=15.0, centres_W=centres, **solve_kwargs)
            results.append((res, info, info.extra))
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
    res2, _ = track(cameras, layout, blobs, T0, gate_px=4.0, centres_W=centres, **solve_kwargs)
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

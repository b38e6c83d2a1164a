"""Tracking: which blob is which LED, from a prior pose.

Predict the visible LEDs of every camera from the prior pose, gate blob-to-LED distances, and
assign by an optimal assignment per camera (``scipy.optimize.linear_sum_assignment``, the
Hungarian method [1]); a pair whose runner-up (another blob for the LED or another LED for the
blob) is nearly as close is dropped as ambiguous. The solve then runs and the assignment is
repeated from the solved pose with a tight gate; a solve that leaves blobs near predicted LEDs
unexplained is a partial fit and is rejected.

References
----------
[1] H. W. Kuhn, "The Hungarian method for the assignment problem", Naval Research Logistics
    Quarterly 2, 83-97, 1955; D. F. Crouse, "On implementing 2D rectangular assignment algorithms",
    IEEE Trans. Aerospace and Electronic Systems 52(4), 1679-1696, 2016 (scipy's algorithm).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from cabletrack.pose.layout import LedLayout
from cabletrack.pose.solve import PoseResult, SolveInfo, solve_checked
from cabletrack.pose.blobs import Blobs
from cabletrack.pose.kernels import associate_pose, unexplained_pose
from cabletrack.pose.visibility import compiled_inputs, visible_leds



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
    args = compiled_inputs(cameras, layout, cone_margin_rad=cone_margin_rad, centres_W=centres_W)
    if args is not None:
        # compiled (pose/kernels.py), prediction included: the same gating, shift, assignment and
        # ambiguity test
        T = np.asarray(T_W_R, float)
        b, l, n_amb = associate_pose(*args, np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]),
                                     *blobs.by_camera(), float(gate_px), float(align_px), float(ambiguity_ratio),
                                     float(ambiguity_margin_px))
        return b, l, int(n_amb)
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
          **solve_kwargs) -> tuple[PoseResult, SolveInfo]:
    """Identify from a prior pose and solve; then re-identify from the solution and solve again.

    A valid solve is then checked for consistency (``unexplained_blobs``): when 3 or more, and at
    least a fifth of the inliers, of the unused blobs sit near predicted LEDs that the pose leaves
    unexplained, or when fewer than ``min_match_fraction`` of the LEDs it predicts visible (in the
    cameras that reported blobs) are seen, the result is invalid ("inconsistent identification");
    tracking then starts once more from that partial fit (nearer than the prior, when the prior was
    too far off for the gate) and keeps the new result if it is valid. The wide-gate assignments
    first align each camera's predictions to its blobs (``associate``'s ``align_px`` [px]).

    Returns (PoseResult, SolveInfo); ``info.extra`` holds the identification's figures
    ("assigned", "ambiguous", "gate_px", "unexplained", "match_fraction").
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
        key = (b.tobytes(), l.tobytes())
        if key == prev:
            break  # the assignment is confirmed: the solve is already done
        prev = key
        r, i = solve_checked(cameras, layout.positions_m, blobs.camera_index[b], l, blobs.uv[b],
                             blobs.sigma_px[b], T, **solve_kwargs)
        r.blob_index = b
        finite = math.isfinite(r.T_W_R.sum())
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
    info.extra.update(stats)
    return res, info


def unexplained_blobs(cameras: Sequence, layout: LedLayout, blobs: Blobs, res: PoseResult, *,
                      gate_px: float = 60.0, centres_W=None) -> tuple[int, int]:
    """How many unused blobs lie within ``gate_px`` of a predicted visible LED that no inlier
    explains, one blob per LED (optimal assignment per camera); and how many LEDs are predicted
    visible in the cameras that reported blobs.

    A pose that fits part of the LEDs (one ring's circle has a two-fold ambiguity of its tilt) and
    leaves the other ring's blobs unexplained passes the residual test but not this one.
    """
    args = compiled_inputs(cameras, layout, centres_W=centres_W)
    if args is not None:
        used = res.blob_index is not None and len(res.blob_index)
        bi = res.blob_index if used else np.zeros(0, np.int64)
        li = res.led_index if used else np.zeros(0, np.int64)
        R, t = np.ascontiguousarray(res.T_W_R[:3, :3]), np.ascontiguousarray(res.T_W_R[:3, 3])
        n, n_pred = unexplained_pose(*args, R, t, *blobs.by_camera(), blobs.camera_index, bi, li, float(gate_px))
        return int(n), int(n_pred)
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

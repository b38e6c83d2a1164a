"""The network's self-calibration end to end: initialise, bundle-adjust with outlier rejection, datum.

:func:`calibrate_network` is what ``cabletrack calib extrinsic`` runs. See
docs/calibration-extrinsic.md for the method and the validation.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np

from cabletrack.calibration.bundle import (INTRINSIC_NAMES, BundleProblem, BundleResult, NetworkIntrinsics,
                                           bundle_adjust)
from cabletrack.calibration.datum import NetworkInWorld, network_to_world
from cabletrack.calibration.errors import CalibrationError
from cabletrack.calibration.initialise import InitResult, initialise_network
from cabletrack.calibration.observations import ObservationSet
from cabletrack.exchange.targets import id_key, target_id
from cabletrack.geometry.transforms import R_from_rvec, T_from_rvec_tvec, rvec_from_R

log = logging.getLogger(__name__)

__all__ = ["CalibrationError", "NetworkCalibration", "calibrate_network", "SELF_CAL_INTRINSICS"]

SELF_CAL_INTRINSICS = ("f", "cx", "cy", "k1", "k2")


@dataclass
class NetworkCalibration:
    """Result of :func:`calibrate_network`.

    camera_names; rvec, tvec (n_cam, 3) T_C_W in the output frame (W when a datum was applied,
    else the network frame N: the reference camera at the origin and the first baseline 1);
    K (n_cam, 3, 3), dist (n_cam, 5); X (n_points, 3) points in the output frame (NaN where
    unused); used (n_obs,) bool observations kept; error_px (n_obs,) reprojection error norms
    (NaN where unused), both over ``observations`` (the input with repeated sightings merged); stats; cov_pose (n_cam, 6, 6) in the output frame; intrinsics_std
    (n_cam, n_free); world: NetworkInWorld or None; bundle: the final BundleResult;
    reference_camera: the camera that holds the network frame; datum: how the world frame was
    fixed (method, targets, target_rms_m, scale, similarity_std), None without reference targets;
    cameras: the calibrated ``CameraModel`` (network frame) when the intrinsics were given as
    cameras (any model), else None. For a fisheye or omnidir camera ``dist`` holds its model's
    coefficients (zero-padded).
    """

    camera_names: list
    rvec: np.ndarray
    tvec: np.ndarray
    K: np.ndarray
    dist: np.ndarray
    X: np.ndarray
    used: np.ndarray
    error_px: np.ndarray
    stats: dict
    cov_pose: np.ndarray | None
    intrinsics_std: np.ndarray | None
    free_intrinsics: tuple
    frame: str
    world: NetworkInWorld | None = None
    bundle: BundleResult | None = None
    reference_camera: str = ""
    datum: dict | None = None
    observations: ObservationSet | None = None
    cameras: list | None = None

    @property
    def T_C_W(self) -> np.ndarray:
        """(n_cam, 4, 4) camera poses in the output frame."""
        return T_from_rvec_tvec(self.rvec, self.tvec)

    @property
    def centres(self) -> np.ndarray:
        """(n_cam, 3) camera centres in the output frame."""
        return -np.einsum("nji,nj->ni", R_from_rvec(self.rvec), self.tvec)


def _stats(obs: ObservationSet, used: np.ndarray, e: np.ndarray) -> dict:
    per, per_rms = [], []
    for c in range(obs.n_cameras):
        m = used & (obs.cam == c)
        per.append(float(np.mean(e[m])) if m.any() else float("nan"))
        per_rms.append(float(np.sqrt(np.mean(e[m] ** 2))) if m.any() else float("nan"))
    eu = e[used]
    return {"mean_reprojection_px": float(np.mean(eu)), "std_reprojection_px": float(np.std(eu)),
            "rms_reprojection_px": float(np.sqrt(np.mean(eu**2))), "median_reprojection_px": float(np.median(eu)),
            "max_reprojection_px": float(np.max(eu)), "per_camera_mean_px": per, "per_camera_rms_px": per_rms,
            "observations_used": int(used.sum()), "outliers": int((~used).sum()),
            "points": int(len(np.unique(obs.point[used])))}


def calibrate_network(obs: ObservationSet, *, intrinsics: dict | None = None, free_intrinsics=None,
                      reference: dict | None = None, threshold_px: float | None = None, outlier_sigmas: float = 5.0,
                      min_outlier_px: float = 1.5, max_passes: int = 3, loss: str = "huber",
                      min_points: int = 12, layout: dict | None = None, seed: int = 0) -> tuple[NetworkCalibration, dict]:
    """Self-calibrate a camera network from point observations.

    Parameters
    ----------
    obs : observations (points with frame-synchronous identities; static targets by id). A point
        seen several times by one camera (a static target in every frame) is merged first
        (ObservationSet.merge_repeated); the result's per-observation arrays refer to the merged set.
    intrinsics : dict camera name -> Intrinsics (pinhole) or ``CameraModel`` (pinhole, fisheye,
        omnidir), or None to self-calibrate (then also ``obs.intrinsics`` is tried).
    free_intrinsics : intrinsic parameters estimated per camera in the final bundle adjustment
        (names from INTRINSIC_NAMES, or with CameraModel intrinsics each camera's
        ``intrinsic_names`` and ``f``); default SELF_CAL_INTRINSICS when self-calibrating, none when
        the intrinsics are given.
    reference : dict target id (str or int) -> (xyz_W (3,) [m], sigma_m) of surveyed reference targets (static
        ids in ``obs``), or None: the result stays in the network frame.
    threshold_px : RANSAC / initial outlier threshold [px]; default 3 with known intrinsics, 10
        when self-calibrating (no distortion model yet: MultiCamSelfCal's Initial-Tolerance).
    outlier_sigmas : after each bundle adjustment, observations with an error above this many
        robust standard deviations (1.4826 MAD per axis, times sqrt(chi2_2 quantile)) are dropped.
    min_outlier_px : the outlier threshold never goes below this [px].
    layout : dict LED id (str or int) -> (3,) position in the body frame [m] of a rigid body seen in every frame
        (the receiver's LED layout, ``plant.led_positions_m``), or None. With a layout, each frame
        is one rigid body (6 unknowns instead of 3 per LED): the scale is known, the cameras that
        see different LEDs of one body are tied together, and the datum fits no scale.

    Returns
    -------
    (NetworkCalibration, info): ``info`` is how the run went (the initialisation's record, the
    outlier passes with their bundle-adjustment iterations, times [s], the rigid bodies used).

    Raises
    ------
    CalibrationError naming the cameras that could not be placed (too little overlap).
    """
    t0 = time.perf_counter()
    # ids are strings (an integer key reads as its decimal string, as in the files)
    reference = {target_id(i): v for i, v in reference.items()} if reference else reference
    layout = {target_id(i): v for i, v in layout.items()} if layout else layout
    intr = intrinsics if intrinsics is not None else (obs.intrinsics or None)
    if intr and not all(n in intr for n in obs.camera_names):
        missing = [n for n in obs.camera_names if n not in intr]
        raise ValueError(f"intrinsics are given for some cameras but not for {missing}")
    if free_intrinsics is None:
        free_intrinsics = () if intr else SELF_CAL_INTRINSICS
    as_cameras = bool(intr) and any(hasattr(v, "intrinsic_names") for v in intr.values())
    bad = [] if as_cameras else [n for n in free_intrinsics if n not in INTRINSIC_NAMES]
    if bad:
        raise ValueError(f"free_intrinsics {bad} not in {INTRINSIC_NAMES}")
    obs = obs.merge_repeated()
    if intr and np.any(obs.image_size <= 0):
        obs = dataclasses.replace(obs, image_size=obs.image_size.copy())  # the caller's sizes stay as they were
        for c, n in enumerate(obs.camera_names):
            if obs.image_size[c, 0] <= 0 and intr[n].width:
                obs.image_size[c] = (intr[n].width, intr[n].height)
    # points seen by a single camera carry no information
    nview = obs.views_per_point()
    if np.any(nview[obs.point] < 2):
        keep_mask = nview[obs.point] >= 2
    else:
        keep_mask = np.ones(obs.n_obs, bool)
    seen_cams = set(np.unique(obs.cam[keep_mask]).tolist())
    never = [obs.camera_names[c] for c in range(obs.n_cameras) if c not in seen_cams]
    if never:
        raise CalibrationError(f"cameras {never} share no point with any other camera: cannot place them", never)
    work = obs.subset(keep_mask)
    if threshold_px is None:
        threshold_px = 3.0 if intr else 10.0
    init: InitResult = initialise_network(work, intrinsics=intr, threshold_px=threshold_px, min_points=min_points,
                                          seed=seed)
    if init.unplaced:
        names = [work.camera_names[c] for c in init.unplaced]
        raise CalibrationError(f"cameras {names} could not be placed: too little overlap with the cameras "
                               f"{[work.camera_names[c] for c in init.placed]} (need {min_points} common "
                               f"triangulated points)", names)
    t_init = time.perf_counter() - t0
    # back to the input's indexing
    sub_pts = np.unique(obs.point[keep_mask])
    X0 = np.full((obs.n_points, 3), np.nan)
    X0[sub_pts] = init.X
    inl = np.zeros(obs.n_obs, bool)
    inl[keep_mask] = init.inlier
    ref_cam, scale_cam = init.placed[0], init.placed[1]
    scale_axis = int(np.argmax(np.abs(init.tvec[scale_cam])))
    rvec, tvec, q = init.rvec.copy(), init.tvec.copy(), init.q.copy()
    cams = init.cameras
    nintr = init.intrinsics
    info = {"init": init.info, "init_time_s": t_init}
    st = _points_structure(obs, X0)
    if layout:
        st, k_scale, binfo = _bodies_structure(obs, X0, layout)
        tvec = tvec * k_scale
        inl |= st.of_obs >= 0  # single-view observations of a body are usable
        info["bodies"] = binfo
        scale = None
    else:
        scale = (scale_cam, scale_axis)
        info.update(scale_camera=obs.camera_names[scale_cam], scale_axis=scale_axis)
    used = inl & (st.of_obs >= 0) & np.isfinite(st.t[np.maximum(st.of_obs, 0), 0])
    passes = []
    ref_ids = sorted(reference, key=id_key) if reference else []
    res: BundleResult | None = None
    for k in range(max_passes):
        used = st.usable(obs, used)
        sidx, s_of = np.unique(st.of_obs[used], return_inverse=True)
        targets = [int(np.searchsorted(sidx, st.static[i])) for i in ref_ids
                   if i in st.static and st.static[i] in sidx]
        prob = BundleProblem(obs.cam[used], s_of.ravel(), obs.uv[used], obs.sigma_px[used], rvec, tvec,
                             np.nan_to_num(st.t[sidx]), None if cams else q, None if cams else init.aspect,
                             tuple(free_intrinsics), (ref_cam,), scale,
                             body=st.body[sidx] if st.body.any() else None,
                             body_rvec=st.r[sidx] if st.body.any() else None,
                             local=st.local[used] if st.body.any() else None, cameras=cams)
        last = k == max_passes - 1
        res, ba_info = bundle_adjust(prob, loss=loss, covariance=True, covariance_points=targets or None,
                            ftol=1e-9 if k else 1e-6)
        rvec, tvec, q = res.rvec, res.tvec, res.q
        cams = res.cameras
        nintr = NetworkIntrinsics(nintr.models, res.intrinsics, nintr.n_theta, nintr.limit)
        st.t[sidx] = res.X
        if res.body_rvec is not None:
            st.r[sidx] = res.body_rvec
        solved = np.zeros(len(st.t), bool)
        solved[sidx] = True
        have = (st.of_obs >= 0) & solved[np.maximum(st.of_obs, 0)]
        err = np.full(obs.n_obs, np.inf)
        hv = np.flatnonzero(have)
        Xw = st.world(hv)
        ch = obs.cam[hv]
        uvp, z = nintr.project(nintr.theta, ch, R_from_rvec(rvec)[ch], tvec[ch], Xw)
        e = np.linalg.norm((uvp - obs.uv[hv]) / obs.sigma_px[hv, None], axis=1)
        err[hv] = np.where(z > 0, e, np.inf)
        r = ((uvp - obs.uv[hv]) / obs.sigma_px[hv, None])[used[hv]]
        sig = 1.4826 * float(np.median(np.abs(r)))
        thr = max(outlier_sigmas * sig, min_outlier_px / float(np.median(obs.sigma_px)))
        new_used = have & (err < thr)
        passes.append({"robust_sigma": sig, "threshold": float(thr), "kept": int(new_used.sum()),
                       "ba_iterations": ba_info.iterations, "ba_time_s": ba_info.time_s,
                       "ba_message": ba_info.stop})
        if np.array_equal(new_used, used) or last:
            break
        used = new_used
    assert res is not None
    info["passes"] = passes
    err_px = np.full(obs.n_obs, np.nan)
    uvp_all = np.full((obs.n_obs, 2), np.nan)
    uvp_all[hv] = uvp
    err_px[used] = np.linalg.norm((uvp_all - obs.uv)[used], axis=1)
    stats = _stats(obs, used, err_px)
    # outliers: observations of an estimated point (or body) rejected by their error; the rest of
    # the unused ones could not be used at all (single view, frame not placed, never triangulated)
    stats["outliers"] = int(np.sum(have & ~used))
    stats["unusable_observations"] = int(np.sum(~have))
    stats["single_view_observations"] = int((~keep_mask).sum())
    npc = 6 + len(free_intrinsics)
    cov_pose = res.cov_cameras[:, :6, :6] if res.cov_cameras is not None else None
    intr_std = (np.sqrt(np.einsum("cii->ci", res.cov_cameras[:, 6:, 6:])) if res.cov_cameras is not None
                and len(free_intrinsics) else None)
    K = np.zeros((obs.n_cameras, 3, 3))
    if cams is None:
        K[:, 0, 0] = q[:, 0]
        K[:, 1, 1] = q[:, 0] * init.aspect
        K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = q[:, 1], q[:, 2], 1.0
        dist = q[:, 3:8]
    else:
        K[:] = [c.K for c in cams]
        nd = max(c.dist.size for c in cams)
        dist = np.zeros((obs.n_cameras, nd))
        for i, c in enumerate(cams):
            dist[i, : c.dist.size] = c.dist
    X_out = st.points_out(obs)
    out = NetworkCalibration(list(obs.camera_names), rvec, tvec, K, dist, X_out, used, err_px, stats, cov_pose,
                             intr_std, tuple(free_intrinsics), "network", None, res,
                             reference_camera=obs.camera_names[ref_cam], cameras=cams)
    if reference:
        _apply_reference(out, obs, st, reference, res, npc, sidx, with_scale=not layout)
    info["total_time_s"] = time.perf_counter() - t0
    out.observations = obs
    return out, info


class _Structure:
    """What the observations see: points (position t) or rigid bodies (pose r, t; body coordinates
    ``local`` per observation). of_obs (n_obs,) structure index (-1: unusable); static: target id ->
    structure index; body (n_s,) bool."""

    def __init__(self, of_obs, t, r, body, local, static, point_of):
        self.of_obs, self.t, self.r, self.body, self.local = of_obs, t, r, body, local
        self.static, self.point_of = static, point_of

    def world(self, k):
        """World points (len(k), 3) seen by observations k."""
        s = self.of_obs[k]
        X = self.t[s].copy()
        b = self.body[s]
        if b.any():
            X[b] += np.einsum("kij,kj->ki", R_from_rvec(self.r[s[b]]), self.local[k[b]])
        return X

    def usable(self, obs, used):
        """Drop structures that the used observations cannot determine."""
        used = used & (self.of_obs >= 0)
        n_s = len(self.t)
        for _ in range(3):
            s = self.of_obs[used]
            nobs = np.bincount(s, minlength=n_s)
            pairs = np.unique(np.stack([s, obs.cam[used]], 1), axis=0)
            ncam = np.bincount(pairs[:, 0], minlength=n_s)
            ok = np.where(self.body, (nobs >= 4) & (ncam >= 2), ncam >= 2)
            new = used & ok[np.maximum(self.of_obs, 0)]
            if np.array_equal(new, used):
                break
            used = new
        return used

    def points_out(self, obs):
        """(n_points, 3) every input point in the output frame (NaN where not estimated)."""
        X = np.full((obs.n_points, 3), np.nan)
        k = np.flatnonzero(self.of_obs >= 0)
        X[obs.point[k]] = self.world(k)
        return X


def _points_structure(obs: ObservationSet, X0) -> _Structure:
    static = {str(obs.point_id[p]): int(p) for p in np.flatnonzero(obs.point_frame < 0)}
    return _Structure(obs.point.copy(), X0.copy(), np.zeros_like(X0), np.zeros(obs.n_points, bool),
                      np.zeros((obs.n_obs, 3)), static, np.arange(obs.n_points))


def _bodies_structure(obs: ObservationSet, X0, layout: dict):
    """Rigid bodies for the frames whose LEDs are in ``layout`` (id -> (3,) body coordinates [m]).

    Each frame's pose and the network's scale come from Umeyama fits of the layout to the LEDs
    triangulated in the initialisation; frames with fewer than 3 triangulated LEDs, or a poor fit
    (rms above 5 % of the layout's size), are dropped.
    """
    from cabletrack.geometry import umeyama

    ids = np.array(sorted(layout), dtype=str)
    L = np.array([layout[i] for i in ids], float)
    size = float(np.sqrt(np.mean(np.sum((L - L.mean(0)) ** 2, axis=1))))
    pf, pid = obs.point_frame, obs.point_id
    is_led = (pf >= 0) & np.isin(pid, ids)
    frames = np.unique(pf[is_led])
    fits = {}
    for f in frames:
        pts = np.flatnonzero(is_led & (pf == f) & np.isfinite(X0[:, 0]))
        if len(pts) < 3:
            continue
        Lf = L[np.searchsorted(ids, pid[pts])]
        s, R, t = umeyama(Lf, X0[pts], degenerate="nan")  # LEDs on one line: NaN rms, frame dropped
        rms = np.sqrt(np.mean(np.sum((X0[pts] - (s * Lf @ R.T + t)) ** 2, axis=1)))
        if rms < 0.05 * size * s:
            fits[int(f)] = (s, R, t)
    if len(fits) < 3:
        raise CalibrationError(f"only {len(fits)} frames have 3 or more triangulated layout LEDs; "
                               "cannot use the rigid layout")
    k = 1.0 / float(np.median([v[0] for v in fits.values()]))
    static_pts = np.flatnonzero(pf < 0)
    other_pts = np.flatnonzero((pf >= 0) & ~is_led)
    fl = sorted(fits)
    n_b = len(fl)
    n_s = n_b + len(static_pts) + len(other_pts)
    t = np.full((n_s, 3), np.nan)
    r = np.zeros((n_s, 3))
    body = np.zeros(n_s, bool)
    body[:n_b] = True
    for j, f in enumerate(fl):
        _, R, tt = fits[f]
        t[j] = tt * k
        r[j] = rvec_from_R(R)
    sp = np.concatenate([static_pts, other_pts])
    t[n_b:] = X0[sp] * k
    point_struct = np.full(obs.n_points, -1)
    point_struct[sp] = n_b + np.arange(len(sp))
    frame_struct = {f: j for j, f in enumerate(fl)}
    of_obs = point_struct[obs.point]
    local = np.zeros((obs.n_obs, 3))
    ko = np.flatnonzero(is_led[obs.point])
    fs = np.array([frame_struct.get(int(f), -1) for f in pf[obs.point[ko]]], dtype=int)
    of_obs[ko] = fs
    local[ko] = L[np.searchsorted(ids, pid[obs.point[ko]])]
    static = {str(pid[p]): int(point_struct[p]) for p in static_pts}
    info = {"frames_as_bodies": n_b, "frames_dropped": int(len(frames) - n_b), "initial_scale": k}
    return _Structure(of_obs, t, r, body, local, static, point_struct), k, info


def _apply_reference(out: NetworkCalibration, obs: ObservationSet, st: _Structure, reference: dict,
                     res: BundleResult, npc: int, sidx: np.ndarray, *, with_scale: bool) -> None:
    ids, XW, sd, kept = [], [], [], []
    for i in sorted(reference, key=id_key):
        if i not in st.static:
            continue
        s = st.static[i]
        k = int(np.searchsorted(sidx, s))
        if k >= len(sidx) or sidx[k] != s or k not in res.param_index.get("points", {}):
            continue
        xyz, sig = reference[i]
        ids.append(i)
        XW.append(np.asarray(xyz, float))
        sd.append(float(sig))
        kept.append(k)
    if len(ids) < 3:
        raise CalibrationError(f"only {len(ids)} reference targets were seen by two or more cameras "
                               f"(ids {ids}); the datum needs at least 3")
    n_cam = len(out.camera_names)
    idx = np.concatenate([np.arange(c * npc, c * npc + 6) for c in range(n_cam)]
                         + [np.arange(res.param_index["points"][k].start, res.param_index["points"][k].stop)
                            for k in kept])
    cov = res.cov_joint[np.ix_(idx, idx)]
    w = network_to_world(out.rvec, out.tvec, res.X[kept], np.array(XW), cov_joint=cov, sigma_W_m=np.array(sd),
                         with_scale=with_scale)
    sim = w.similarity
    out.world = w
    out.X = sim.apply(out.X)
    out.rvec, out.tvec = w.rvec, w.tvec
    out.cov_pose = w.cov_pose
    out.frame = "world"
    out.datum = {"method": "reference targets (Umeyama 1991)" + ("" if with_scale else ", rigid: scale from the layout"),
                 "targets": ids, "target_rms_m": sim.rms_m, "scale": sim.s,
                 "similarity_std": np.sqrt(np.diag(sim.cov)).tolist() if sim.cov is not None else None}

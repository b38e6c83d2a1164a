"""The network's self-calibration end to end: initialise, bundle-adjust with outlier rejection, datum.

:func:`calibrate_network` is what ``cabletrack calib extrinsic`` runs. See
docs/calibration-extrinsic.md for the method and the validation.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from cabletrack.calibration.bundle import INTRINSIC_NAMES, BundleProblem, BundleResult, bundle_adjust
from cabletrack.calibration.datum import NetworkInWorld, network_to_world
from cabletrack.calibration.initialise import InitResult, initialise_network
from cabletrack.calibration.observations import Observations
from cabletrack.geometry.transforms import R_from_rvec, T_from_rvec_tvec

log = logging.getLogger(__name__)

__all__ = ["CalibrationError", "NetworkCalibration", "calibrate_network", "SELF_CAL_INTRINSICS"]

SELF_CAL_INTRINSICS = ("f", "cx", "cy", "k1", "k2")


class CalibrationError(ValueError):
    """The network cannot be calibrated; ``unplaced`` names the cameras that could not be placed."""

    def __init__(self, message: str, unplaced=()):
        super().__init__(message)
        self.unplaced = list(unplaced)


@dataclass
class NetworkCalibration:
    """Result of :func:`calibrate_network`.

    camera_names; rvec, tvec (n_cam, 3) T_C_W in the output frame (W when a datum was applied,
    else the network frame N: the reference camera at the origin and the first baseline 1);
    K (n_cam, 3, 3), dist (n_cam, 5); X (n_points, 3) points in the output frame (NaN where
    unused); used (n_obs,) bool observations kept; error_px (n_obs,) reprojection error norms
    (NaN where unused); stats; cov_pose (n_cam, 6, 6) in the output frame; intrinsics_std
    (n_cam, n_free); world: NetworkInWorld or None; bundle: the final BundleResult; info.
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
    info: dict = field(default_factory=dict)

    @property
    def T_C_W(self) -> np.ndarray:
        """(n_cam, 4, 4) camera poses in the output frame."""
        return T_from_rvec_tvec(self.rvec, self.tvec)

    @property
    def centres(self) -> np.ndarray:
        """(n_cam, 3) camera centres in the output frame."""
        return -np.einsum("nji,nj->ni", R_from_rvec(self.rvec), self.tvec)


def _stats(obs: Observations, used: np.ndarray, e: np.ndarray) -> dict:
    per = []
    for c in range(obs.n_cameras):
        m = used & (obs.cam == c)
        per.append(float(np.mean(e[m])) if m.any() else float("nan"))
    eu = e[used]
    return {"mean_reprojection_px": float(np.mean(eu)), "std_reprojection_px": float(np.std(eu)),
            "rms_reprojection_px": float(np.sqrt(np.mean(eu**2))), "median_reprojection_px": float(np.median(eu)),
            "max_reprojection_px": float(np.max(eu)), "per_camera_mean_px": per,
            "observations_used": int(used.sum()), "outliers": int((~used).sum()),
            "points": int(len(np.unique(obs.point[used])))}


def calibrate_network(obs: Observations, *, intrinsics: dict | None = None, free_intrinsics=None,
                      reference: dict | None = None, threshold_px: float | None = None, outlier_sigmas: float = 5.0,
                      min_outlier_px: float = 1.5, max_passes: int = 3, loss: str = "huber",
                      min_points: int = 12, seed: int = 0) -> NetworkCalibration:
    """Self-calibrate a camera network from point observations.

    Parameters
    ----------
    obs : observations (points with frame-synchronous identities; static targets by id).
    intrinsics : dict camera name -> Intrinsics, or None to self-calibrate (then also
        ``obs.intrinsics`` is tried).
    free_intrinsics : intrinsic parameters estimated per camera in the final bundle adjustment
        (names from INTRINSIC_NAMES); default SELF_CAL_INTRINSICS when self-calibrating, none when
        the intrinsics are given.
    reference : dict target id -> (xyz_W (3,) [m], sigma_m) of surveyed reference targets (static
        ids in ``obs``), or None: the result stays in the network frame.
    threshold_px : RANSAC / initial outlier threshold [px]; default 3 with known intrinsics, 10
        when self-calibrating (no distortion model yet: MultiCamSelfCal's Initial-Tolerance).
    outlier_sigmas : after each bundle adjustment, observations with an error above this many
        robust standard deviations (1.4826 MAD per axis, times sqrt(chi2_2 quantile)) are dropped.
    min_outlier_px : the outlier threshold never goes below this [px].

    Raises
    ------
    CalibrationError naming the cameras that could not be placed (too little overlap).
    """
    t0 = time.perf_counter()
    intr = intrinsics if intrinsics is not None else (obs.intrinsics or None)
    if intr and not all(n in intr for n in obs.camera_names):
        missing = [n for n in obs.camera_names if n not in intr]
        raise ValueError(f"intrinsics are given for some cameras but not for {missing}")
    if free_intrinsics is None:
        free_intrinsics = () if intr else SELF_CAL_INTRINSICS
    bad = [n for n in free_intrinsics if n not in INTRINSIC_NAMES]
    if bad:
        raise ValueError(f"free_intrinsics {bad} not in {INTRINSIC_NAMES}")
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
    ref_cam, scale_cam = init.placed[0], init.placed[1]
    scale_axis = int(np.argmax(np.abs(init.tvec[scale_cam])))
    used = init.inlier & np.isfinite(init.X[work.point, 0])
    rvec, tvec, q, X = init.rvec, init.tvec, init.q, init.X
    passes = []
    ref_ids = sorted(reference) if reference else []
    res: BundleResult | None = None
    for k in range(max_passes):
        nv = np.bincount(work.point[used], minlength=work.n_points)
        used &= nv[work.point] >= 2
        pts, pidx = np.unique(work.point[used], return_inverse=True)
        Xk = X[pts].copy()
        bad_x = ~np.isfinite(Xk[:, 0])
        if bad_x.any():
            Xk[bad_x] = 0.0
        cov_pts = [int(np.searchsorted(pts, work.static_point(i))) for i in ref_ids
                   if work.static_point(i) >= 0 and work.static_point(i) in pts]
        prob = BundleProblem(work.cam[used], pidx.ravel(), work.uv[used], work.sigma_px[used], rvec, tvec, Xk, q,
                             init.aspect, tuple(free_intrinsics), (ref_cam,), (scale_cam, scale_axis))
        last = k == max_passes - 1
        res = bundle_adjust(prob, loss=loss, covariance=True, covariance_points=cov_pts or None,
                            ftol=1e-9 if k else 1e-6)
        rvec, tvec, q = res.rvec, res.tvec, res.q
        X = np.full_like(X, np.nan)
        X[pts] = res.X
        # outliers over every observation of a placed camera with a known point
        uv_all = np.full((work.n_obs, 2), np.nan)
        have = np.isfinite(X[work.point, 0])
        from cabletrack.calibration.bundle import project
        hv = np.flatnonzero(have)
        uvp, z = project(q[work.cam[hv]], init.aspect[work.cam[hv]], rvec[work.cam[hv]], tvec[work.cam[hv]],
                         X[work.point[hv]])
        uv_all[hv] = uvp
        err = np.linalg.norm((uv_all - work.uv) / work.sigma_px[:, None], axis=1)
        r = (uv_all[used] - work.uv[used]) / work.sigma_px[used, None]
        sig = 1.4826 * np.median(np.abs(r))
        thr = max(outlier_sigmas * sig, min_outlier_px / float(np.median(work.sigma_px)))
        new_used = have & (err < thr)
        new_used[hv[z <= 0]] = False
        passes.append({"robust_sigma": float(sig), "threshold": float(thr), "kept": int(new_used.sum()),
                       "ba_iterations": res.info["iterations"], "ba_time_s": res.info["time_s"]})
        if np.array_equal(new_used, used) or last:
            used = used & new_used if last else new_used
            break
        used = new_used
    assert res is not None
    err_px = np.full(work.n_obs, np.nan)
    err_px[used] = res.error_px if len(res.error_px) == used.sum() else np.linalg.norm(
        (uv_all - work.uv)[used], axis=1)
    # rebuild the errors of the final solution for all used observations
    err_px[used] = np.linalg.norm((uv_all - work.uv)[used], axis=1)
    stats = _stats(work, used, err_px)
    stats["observations_in"] = obs.n_obs
    stats["single_view_observations"] = int((~keep_mask).sum())
    npc = 6 + len(free_intrinsics)
    cov_pose = res.cov_cameras[:, :6, :6] if res.cov_cameras is not None else None
    intr_std = (np.sqrt(np.einsum("cii->ci", res.cov_cameras[:, 6:, 6:])) if res.cov_cameras is not None
                and len(free_intrinsics) else None)
    K = np.zeros((work.n_cameras, 3, 3))
    K[:, 0, 0] = q[:, 0]
    K[:, 1, 1] = q[:, 0] * init.aspect
    K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = q[:, 1], q[:, 2], 1.0
    dist = q[:, 3:8]
    out = NetworkCalibration(list(work.camera_names), rvec, tvec, K, dist, X, used, err_px, stats, cov_pose,
                             intr_std, tuple(free_intrinsics), "network", None, res,
                             {"init": init.info, "passes": passes, "reference_camera": work.camera_names[ref_cam],
                              "scale_camera": work.camera_names[scale_cam], "scale_axis": scale_axis,
                              "init_time_s": t_init})
    if reference:
        _apply_reference(out, work, reference, res, npc, pts)
    out.info["total_time_s"] = time.perf_counter() - t0
    return out


def _apply_reference(out: NetworkCalibration, work: Observations, reference: dict, res: BundleResult, npc: int,
                     pts: np.ndarray) -> None:
    ids, XW, sd, kept = [], [], [], []
    for i in sorted(reference):
        p = work.static_point(i)
        if p < 0 or not np.isfinite(out.X[p, 0]):
            continue
        k = int(np.searchsorted(pts, p))
        if k >= len(pts) or pts[k] != p or k not in res.param_index.get("points", {}):
            continue
        xyz, s = reference[i]
        ids.append(i)
        XW.append(np.asarray(xyz, float))
        sd.append(float(s))
        kept.append(k)
    if len(ids) < 3:
        raise CalibrationError(f"only {len(ids)} reference targets were seen by two or more cameras "
                               f"(ids {ids}); the datum needs at least 3")
    n_cam = len(out.camera_names)
    idx = np.concatenate([np.concatenate([np.arange(c * npc, c * npc + 6) for c in range(n_cam)])]
                         + [np.arange(res.param_index["points"][k].start, res.param_index["points"][k].stop)
                            for k in kept])
    cov = res.cov_joint[np.ix_(idx, idx)]
    w = network_to_world(out.rvec, out.tvec, res.X[kept], np.array(XW), cov_joint=cov, sigma_W_m=np.array(sd))
    sim = w.similarity
    out.world = w
    out.X = sim.apply(out.X)
    out.rvec, out.tvec = w.rvec, w.tvec
    out.cov_pose = w.cov_pose
    out.frame = "world"
    out.info["datum"] = {"method": "reference targets (Umeyama 1991)", "targets": ids,
                         "target_rms_m": sim.rms_m, "scale": sim.s,
                         "similarity_std": np.sqrt(np.diag(sim.cov)).tolist() if sim.cov is not None else None}

"""Initial camera poses and points for the bundle adjustment, from nothing but the observations.

Steps (Hartley and Zisserman, Multiple View Geometry, 2nd ed., 2003; Schoenberger and Frahm,
"Structure-from-motion revisited", CVPR 2016, for the incremental scheme):

1. Intrinsics: known (K, distortion) are used to normalise the points. Unknown ones are
   self-calibrated: square pixels, principal point at the image centre, and one focal length per
   camera found from the fundamental matrices of the camera pairs (RANSAC) by the criterion of
   Mendonca and Cipolla ("A simple technique for self-calibration", CVPR 1999): the essential
   matrix ``E = K_j^T F K_i`` of the true focal lengths has two equal singular values.
2. The pair with the most inlier correspondences gives the first two poses: essential matrix by
   RANSAC (Nister's five-point solver in OpenCV), decomposed with the cheirality test; the
   baseline is 1 (the scale is free until the datum).
3. Every other camera, the one that sees most of the points triangulated so far first, is
   registered by PnP with RANSAC; then every point seen by two placed cameras is triangulated
   (linear multi-view DLT), and observations whose reprojection error exceeds the threshold, or
   points behind a camera, are rejected. A short bundle adjustment follows each registration.

A camera that shares too few points with the placed ones cannot be registered: it is reported
in ``unplaced`` (the caller turns that into an error that names it).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import minimize_scalar

from cabletrack.calibration.bundle import BundleProblem, NetworkIntrinsics, bundle_adjust, intrinsics_from_K
from cabletrack.calibration.observations import ObservationSet
from cabletrack.camera.models import CameraModel
from cabletrack.geometry.transforms import R_from_rvec, rvec_from_R

log = logging.getLogger(__name__)

__all__ = ["InitResult", "initialise_network", "triangulate", "focal_self_calibration", "normalise_points"]


@dataclass
class InitResult:
    """Initial network. rvec, tvec (n_cam, 3) T_C_W (NaN for unplaced cameras); X (n_points, 3)
    (NaN where not triangulated); q (n_cam, 8) intrinsics; aspect (n_cam,); inlier (n_obs,) bool;
    placed / unplaced camera indices in registration order; info record; cameras: the given
    ``CameraModel`` intrinsics (any model) or None (pinhole, q and aspect)."""

    rvec: np.ndarray
    tvec: np.ndarray
    X: np.ndarray
    q: np.ndarray
    aspect: np.ndarray
    inlier: np.ndarray
    placed: list
    unplaced: list
    info: dict = field(default_factory=dict)
    cameras: list | None = None

    @property
    def intrinsics(self) -> NetworkIntrinsics:
        return (NetworkIntrinsics.from_cameras(self.cameras) if self.cameras is not None
                else NetworkIntrinsics.from_q(self.q, self.aspect))


def normalise_points(uv, q, aspect) -> np.ndarray:
    """Undistorted normalised image coordinates (n, 2) of pixels uv (n, 2) for intrinsics q (8,)."""
    K = np.array([[q[0], 0, q[1]], [0, q[0] * aspect, q[2]], [0, 0, 1.0]])
    d = np.array([q[3], q[4], q[5], q[6], q[7]])
    if not np.any(d):
        return (np.asarray(uv, float) - q[1:3]) / np.array([q[0], q[0] * aspect])
    out = cv2.undistortPoints(np.asarray(uv, np.float64).reshape(-1, 1, 2), K, d,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
    return out.reshape(-1, 2)


def triangulate(Rs, ts, xn, point, cam, n_points) -> np.ndarray:
    """Linear multi-view triangulation (DLT, Hartley and Zisserman 2003, Sec. 12.2), vectorised.

    Rs, ts : (n_cam, 3, 3), (n_cam, 3) poses T_C_W; xn : (n_obs, 2) normalised coordinates;
    point, cam : (n_obs,) indices. Returns X (n_points, 3) [m], NaN where fewer than 2 views.
    """
    P = np.concatenate([Rs, ts[:, :, None]], axis=2)[cam]  # (n_obs, 3, 4)
    rows = np.concatenate([xn[:, 0:1] * P[:, 2] - P[:, 0], xn[:, 1:2] * P[:, 2] - P[:, 1]], axis=1)
    rows = rows.reshape(-1, 2, 4)
    # Normal matrix per point: sum of row outer products (4x4), smallest eigenvector.
    M = np.einsum("nki,nkj->nij", rows, rows)
    A = np.zeros((n_points, 4, 4))
    np.add.at(A, point, M)
    nview = np.bincount(point, minlength=n_points)
    X = np.full((n_points, 3), np.nan)
    ok = nview >= 2
    if np.any(ok):
        _, V = np.linalg.eigh(A[ok])
        h = V[:, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            X[ok] = h[:, :3] / h[:, 3:4]
    return X


def _mendonca_cost(F, fi, fj, ci, cj) -> float:
    Ki = np.array([[fi, 0, ci[0]], [0, fi, ci[1]], [0, 0, 1.0]])
    Kj = np.array([[fj, 0, cj[0]], [0, fj, cj[1]], [0, 0, 1.0]])
    s = np.linalg.svd(Kj.T @ F @ Ki, compute_uv=False)
    return float((s[0] - s[1]) / (s[0] + s[1]))


def focal_self_calibration(obs: ObservationSet, *, min_common: int = 30, threshold_px: float = 2.0,
                           seed: int = 0) -> tuple[np.ndarray, dict]:
    """Focal lengths (n_cam,) [px] from fundamental matrices, square pixels, principal point at the centre.

    One focal length common to all cameras minimises the summed Mendonca-Cipolla cost over the
    pairs (a 1-D search that cannot fall into one pair's degenerate valley); it is then refined per
    camera, each in turn, in [0.7, 1.4] of the common value. Returns the focal lengths and an info
    record (pairs used, common focal, costs).
    """
    cv2.setRNGSeed(seed)
    n = obs.n_cameras
    centre = (obs.image_size - 1) / 2.0
    A = np.full((obs.n_points, n), -1, dtype=int)
    A[obs.point, obs.cam] = np.arange(obs.n_obs)
    pairs = []
    for i in range(n):
        for j in range(i + 1, n):
            both = np.flatnonzero((A[:, i] >= 0) & (A[:, j] >= 0))
            if len(both) < max(min_common, 8):
                continue
            xi, xj = obs.uv[A[both, i]], obs.uv[A[both, j]]
            F, m = cv2.findFundamentalMat(xi, xj, cv2.FM_RANSAC, threshold_px, 0.9999, 5000)
            if F is None or F.shape != (3, 3):
                continue
            pairs.append((i, j, F, int(m.sum())))
    if not pairs:
        raise ValueError("no camera pair shares enough points to self-calibrate the focal lengths "
                         f"(need {min_common} common points)")
    scale = float(np.max(obs.image_size))

    def total(fs):
        return sum(w * _mendonca_cost(F, fs[i], fs[j], centre[i], centre[j]) for i, j, F, w in pairs)

    grid = np.geomspace(0.3, 5.0, 300) * scale
    costs = [total(np.full(n, g)) for g in grid]
    k = int(np.argmin(costs))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    f0 = minimize_scalar(lambda g: total(np.full(n, g)), bounds=(lo, hi), method="bounded").x
    fs = np.full(n, f0)
    seen = {i for p in pairs for i in p[:2]}
    for _ in range(3):
        for c in sorted(seen):
            def cost_c(g, c=c):
                f2 = fs.copy()
                f2[c] = g
                return total(f2)
            fs[c] = minimize_scalar(cost_c, bounds=(0.7 * f0, 1.4 * f0), method="bounded").x
    return fs, {"pairs": [(i, j, w) for i, j, _, w in pairs], "common_focal_px": float(f0),
                "cost": float(total(fs))}


def _reproj_err(rv, tv, intr: NetworkIntrinsics, X, obs_uv, cam, pt):
    uv, z = intr.project(intr.theta, cam, R_from_rvec(rv)[cam], tv[cam], X[pt])
    e = np.linalg.norm(uv - obs_uv, axis=1)
    return np.where(z > 0, e, np.inf)


def initialise_network(obs: ObservationSet, *, intrinsics: dict | None = None, threshold_px: float = 3.0,
                       min_points: int = 12, refine_each_step: bool = True, seed: int = 0) -> InitResult:
    """Initial poses (reference camera at the origin, first baseline 1) and points.

    Parameters
    ----------
    obs : the observations.
    intrinsics : dict camera name -> Intrinsics (K, dist: pinhole) or ``CameraModel`` (any model),
        for every camera, or None to self-calibrate (square pixels, principal point at the centre,
        focal length from the fundamental matrices).
    threshold_px : RANSAC and outlier threshold [px].
    min_points : fewest triangulated points a camera must see to be registered by PnP.
    """
    cv2.setRNGSeed(seed)
    n = obs.n_cameras
    info: dict = {}
    q = np.zeros((n, 8))
    aspect = np.ones(n)
    cameras = None
    if intrinsics and any(isinstance(v, CameraModel) for v in intrinsics.values()):
        missing = [c for c in obs.camera_names if c not in intrinsics]
        if missing:
            raise ValueError(f"intrinsics missing for cameras {missing}")
        cameras = [_as_camera(name, intrinsics[name]) for name in obs.camera_names]
        q[:] = np.nan
        for c, cam in enumerate(cameras):
            if cam.model == "pinhole":
                q[c], aspect[c] = intrinsics_from_K(cam.K, cam.dist)
            else:
                aspect[c] = cam.K[1, 1] / cam.K[0, 0]
        info["intrinsics"] = "given"
    elif intrinsics:
        missing = [c for c in obs.camera_names if c not in intrinsics]
        if missing:
            raise ValueError(f"intrinsics missing for cameras {missing}")
        for c, name in enumerate(obs.camera_names):
            q[c], aspect[c] = intrinsics_from_K(intrinsics[name].K, intrinsics[name].dist)
        info["intrinsics"] = "given"
    else:
        if np.any(obs.image_size <= 0):
            raise ValueError("the image sizes are unknown (JSON Lines observations do not carry them), and they are "
                             "needed to self-calibrate the intrinsics: give the intrinsics (--intrinsics cams.yaml)")
        fs, finfo = focal_self_calibration(obs, threshold_px=threshold_px, seed=seed)
        q[:, 0] = fs
        q[:, 1:3] = (obs.image_size - 1) / 2.0
        info["intrinsics"] = "self-calibrated"
        info["focal_self_calibration"] = finfo
    xn = np.zeros((obs.n_obs, 2))
    for c in range(n):
        m = obs.cam == c
        if cameras is None:
            xn[m] = normalise_points(obs.uv[m], q[c], aspect[c])
        else:
            rays, _ = cameras[c].unproject(obs.uv[m])
            with np.errstate(invalid="ignore", divide="ignore"):
                xn[m] = rays[:, :2] / rays[:, 2:3]
    intr = (NetworkIntrinsics.from_cameras(cameras) if cameras is not None
            else NetworkIntrinsics.from_q(q, aspect))
    f_mean = float(np.mean(intr.theta[:, 0]))
    thr_n = threshold_px / f_mean

    A = np.full((obs.n_points, n), -1, dtype=int)
    A[obs.point, obs.cam] = np.arange(obs.n_obs)
    # 2. best pair
    best = None
    for i in range(n):
        for j in range(i + 1, n):
            both = np.flatnonzero((A[:, i] >= 0) & (A[:, j] >= 0))
            if len(both) < max(min_points, 8):
                continue
            x1, x2 = xn[A[both, i]], xn[A[both, j]]
            E, m = cv2.findEssentialMat(x1, x2, np.eye(3), cv2.RANSAC, 0.9999, thr_n)
            if E is None or E.shape != (3, 3):
                continue
            ninl, R, t, m2 = cv2.recoverPose(E, x1, x2, np.eye(3), mask=m.copy())
            if best is None or ninl > best[0]:
                best = (ninl, i, j, R, t.ravel(), both[m2.ravel() > 0])
    if best is None:
        raise ValueError(f"no pair of cameras shares {min_points} points: cannot start; cameras {obs.camera_names}")
    _, i0, j0, R, t, _ = best
    info["initial_pair"] = (obs.camera_names[i0], obs.camera_names[j0])
    rvec = np.full((n, 3), np.nan)
    tvec = np.full((n, 3), np.nan)
    rvec[i0], tvec[i0] = 0.0, 0.0
    rvec[j0], tvec[j0] = rvec_from_R(R), t / np.linalg.norm(t)
    placed = [i0, j0]
    inlier = np.ones(obs.n_obs, bool)
    X = np.full((obs.n_points, 3), np.nan)

    def retriangulate():
        nonlocal X
        m = np.isin(obs.cam, placed) & inlier
        Rs = np.zeros((n, 3, 3))
        Rs[placed] = R_from_rvec(rvec[placed])
        ts = np.nan_to_num(tvec)
        Xn = triangulate(Rs, ts, xn[m], obs.point[m], obs.cam[m], obs.n_points)
        X = Xn
        # reject: large reprojection error or behind a camera
        mm = np.flatnonzero(m & np.isfinite(X[obs.point, 0]))
        e = _reproj_err(np.nan_to_num(rvec), ts, intr, X, obs.uv[mm], obs.cam[mm], obs.point[mm])
        bad = ~(e < threshold_px)
        inlier[mm[bad]] = False
        # points left with < 2 inlier views among placed cameras become unknown
        m2 = np.isin(obs.cam, placed) & inlier
        nview = np.bincount(obs.point[m2], minlength=obs.n_points)
        X[nview < 2] = np.nan

    def refine():
        m = np.isin(obs.cam, placed) & inlier & np.isfinite(X[obs.point, 0])
        if m.sum() < 10:
            return
        used, pidx = np.unique(obs.point[m], return_inverse=True)
        cams = np.array(sorted(placed))
        cmap = -np.ones(n, int)
        cmap[cams] = np.arange(len(cams))
        other = [c for c in cams if c != i0]
        prob = BundleProblem(cmap[obs.cam[m]], pidx.ravel(), obs.uv[m], np.ones(int(m.sum())), rvec[cams], tvec[cams],
                             X[used], None if cameras else q[cams], None if cameras else aspect[cams], (),
                             (int(cmap[i0]),),
                             (int(cmap[j0]), int(np.argmax(np.abs(tvec[j0])))) if len(other) else None,
                             cameras=[cameras[i] for i in cams] if cameras else None)
        r, _ = bundle_adjust(prob, loss="huber", f_scale=1.0, max_iter=20, covariance=False, ftol=1e-6)
        rvec[cams], tvec[cams] = r.rvec, r.tvec
        X[used] = r.X

    retriangulate()
    if refine_each_step:
        refine()
        retriangulate()
    unplaced = [c for c in range(n) if c not in placed]
    while unplaced:
        have = np.isfinite(X[:, 0])
        counts = [int(np.sum((A[:, c] >= 0) & have)) for c in unplaced]
        k = int(np.argmax(counts))
        c = unplaced[k]
        if counts[k] < min_points:
            break
        pts = np.flatnonzero((A[:, c] >= 0) & have)
        obj = X[pts].astype(np.float64)
        img = xn[A[pts, c]].astype(np.float64)
        ok, rv, tv, inl = cv2.solvePnPRansac(obj, img, np.eye(3), None, iterationsCount=2000,
                                             reprojectionError=thr_n, confidence=0.9999, flags=cv2.SOLVEPNP_EPNP)
        if not ok or inl is None or len(inl) < min_points:
            log.info("PnP failed for camera %s", obs.camera_names[c])
            break
        inl = inl.ravel()
        rv, tv = cv2.solvePnPRefineLM(obj[inl], img[inl], np.eye(3), None, rv, tv)
        rvec[c], tvec[c] = rv.ravel(), tv.ravel()
        bad = np.setdiff1d(np.arange(len(pts)), inl)
        inlier[A[pts[bad], c]] = False
        placed.append(c)
        unplaced.remove(c)
        retriangulate()
        if refine_each_step:
            refine()
            retriangulate()
    info["placed_order"] = [obs.camera_names[c] for c in placed]
    info["outliers"] = int(np.sum(~inlier & np.isin(obs.cam, placed)))
    return InitResult(rvec, tvec, X, q, aspect, inlier, placed, unplaced, info, cameras)


def _as_camera(name: str, v) -> CameraModel:
    """A CameraModel for the intrinsics ``v`` (a CameraModel, or pinhole Intrinsics K, dist)."""
    if isinstance(v, CameraModel):
        return v
    w, h = (v.width or 1), (v.height or 1)
    return CameraModel(name, "pinhole", w, h, v.K, v.dist)

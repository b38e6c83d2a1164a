"""Intrinsic calibration of one camera from chessboard or dot-grid images, with uncertainty.

Pipeline: ``calibration.board.detect_views`` (chessboards and dot grids, with their rejection
reasons) -> ``calibrate_intrinsics`` (this module: the solve) -> the parameter vectors, Jacobians
and covariance of ``calibration.intrinsic_model`` and the cross-validation comparisons of
``calibration.validation``:

- ``pinhole`` / ``pinhole8``: ``cv2.calibrateCameraExtended`` (Zhang's method [2] and
  Levenberg-Marquardt), 5 coefficients or the rational model (8, ``CALIB_RATIONAL_MODEL``);
  standard deviations from OpenCV's ``stdDeviationsIntrinsics`` (5 coefficients). The rational
  model's numerator and denominator nearly cancel and OpenCV's solver stops early in that flat
  valley: it is polished by our own least squares, and its standard deviations are ours.
- ``fisheye``: ``cv2.fisheye.calibrate`` (Kannala-Brandt [3]) with ``CALIB_CHECK_COND``; a view
  that makes the solver fail (ill-conditioned, or a failed initialisation) is found, dropped,
  named in ``views_rejected`` with the solver's message, and the solve is retried. Standard
  deviations from our own Jacobian at the solution.
- ``omnidir``: our own bundle least squares (scipy's Levenberg-Marquardt, analytic Jacobian) on the Scaramuzza
  polynomial model [4] (fx, fy, cx, cy, b2, b3, b4 with zero skew; the stretch term e is fixed at
  0 because d - e is equivalent to a roll of every view), initialised from a fisheye calibration.

Covariances (ours) are ``s^2 (J^T J)^-1`` marginalised onto the intrinsics with the Schur
complement over the per-view poses, ``s^2 = sum r^2 / (2 N - n_params)``: they cover the
detection noise only, assumed independent and identical, not model error.

Cross-validation (mrcal's habit [5]): the used views are split into two disjoint halves
(alternate views), each half is calibrated alone, and pixels across the image are mapped through
one half's model to rays and back through the other's; the differences (max and RMS, over the
whole image and over the cells where corners were seen) say how well the data pin the model down.

References
----------
[1] A. Duda and U. Frese, "Accurate Detection and Localization of Checkerboard Corners for
    Calibration", BMVC 2018 (OpenCV's ``findChessboardCornersSB``).
[2] Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11):1330-1334,
    2000, doi:10.1109/34.888718.
[3] J. Kannala and S. S. Brandt, IEEE TPAMI 28(8):1335-1340, 2006, doi:10.1109/TPAMI.2006.153.
[4] D. Scaramuzza, A. Martinelli, R. Siegwart, IEEE/RSJ IROS 2006, doi:10.1109/IROS.2006.282372.
[5] D. Kogan, mrcal documentation, "Cross-validation" and "Projection uncertainty", 2019-2024.
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import cv2
import numpy as np

from cabletrack.calibration.board import Board, View
from cabletrack.calibration.errors import CalibrationError  # noqa: F401 (importable from here too)
from cabletrack.calibration.intrinsic_model import (CALIBRATION_MODELS, PARAMETER_NAMES, _residuals_and_jacobian,
                                                    camera_from_parameters, intrinsic_covariance)
from cabletrack.calibration.validation import compare_projections, projection_uncertainty_map
from cabletrack.camera import CameraModel
from cabletrack.geometry import T_from_rvec_tvec, left_jacobian_so3

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------- result
@dataclass
class IntrinsicResult:
    """An intrinsic calibration and its record (see ``calibrate_intrinsics``)."""

    camera: CameraModel
    model: str
    rms_px: float
    per_view_rms_px: dict[str, float]
    parameter_names: list[str]
    parameters: np.ndarray
    std: np.ndarray
    covariance: np.ndarray | None
    views_used: list[str]
    views_rejected: list[dict[str, str]]
    poses: dict[str, np.ndarray]
    observations: dict[str, np.ndarray]
    residuals: dict[str, np.ndarray]
    cross_validation: dict[str, Any] | None = None
    info: dict[str, Any] = field(default_factory=dict)
    projection_uncertainty: dict[str, Any] | None = None

    @property
    def std_by_name(self) -> dict[str, float]:
        return {k: float(v) for k, v in zip(self.parameter_names, self.std)}

    def summary(self) -> dict[str, Any]:
        """JSON-ready record (camera matrix, coefficients, RMS, std devs, views, cross-validation)."""
        return {
            "model": self.model, "camera_model": self.camera.model,
            "image_width": self.camera.width, "image_height": self.camera.height,
            "rms_px": self.rms_px, "per_view_rms_px": self.per_view_rms_px,
            "camera_matrix": self.camera.K, "distortion_coefficients": self.camera.dist,
            "parameters": dict(zip(self.parameter_names, self.parameters.tolist())),
            "std": self.std_by_name,
            "views_used": self.views_used, "views_rejected": self.views_rejected,
            "cross_validation": self.cross_validation, "info": self.info,
            "projection_uncertainty": (None if self.projection_uncertainty is None else
                                       {k: v for k, v in self.projection_uncertainty.items() if k != "std_px"}),
        }


# ---------------------------------------------------------------------------- solvers
_FISHEYE_VIEW = re.compile(r"input array (\d+)")


def _calib_pinhole(model, obj, obs, size):
    flags = cv2.CALIB_RATIONAL_MODEL if model == "pinhole8" else 0
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    o = [obj.astype(np.float32)] * len(obs)
    im = [v.astype(np.float32) for v in obs]
    rms, K, dist, rvecs, tvecs, sd_i, _sd_e, per_view = cv2.calibrateCameraExtended(
        o, im, tuple(size), None, None, flags=flags, criteria=crit)
    nd = 8 if model == "pinhole8" else 5
    dist = dist.ravel()[:nd]
    # OpenCV's stdDeviationsIntrinsics: fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6 ...
    sd = sd_i.ravel()
    std = np.concatenate([sd[:4], sd[4:4 + nd]])
    params = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], dist])
    poses = np.array([T_from_rvec_tvec(r.ravel(), t.ravel()) for r, t in zip(rvecs, tvecs)])
    return params, std, poses, {"solver": "cv2.calibrateCameraExtended", "flags": int(flags), "opencv_rms_px": rms}, []


def _fisheye_once(obj, obs, size, flags, K0=None, D0=None):
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    o = [obj.reshape(1, -1, 3).astype(np.float64)] * len(obs)
    im = [v.reshape(1, -1, 2).astype(np.float64) for v in obs]
    K = np.zeros((3, 3)) if K0 is None else K0.copy()
    D = np.zeros((4, 1)) if D0 is None else D0.copy()
    return cv2.fisheye.calibrate(o, im, tuple(size), K, D, flags=flags, criteria=crit)


def _short(err: Exception) -> str:
    msg = str(err).strip().splitlines()
    msg = [m for m in msg if m.strip()]
    return (msg[-1] if msg else repr(err)).strip()[:200]


def _fisheye_multistart(obj, obs, size, flags, good_rms_px):
    """cv2.fisheye.calibrate from OpenCV's own start, then (when that fails or lands above
    ``good_rms_px``) from several focal lengths with CALIB_USE_INTRINSIC_GUESS; the best solution,
    the number of starts, or the first error raised when every start fails."""
    w, h = size
    best, first_err, starts = None, None, 0
    guesses = [None] + [s * max(w, h) / math.pi for s in (1.0, 0.5, 0.75, 1.5, 2.0)]
    for f0 in guesses:
        starts += 1
        try:
            if f0 is None:
                out = _fisheye_once(obj, obs, size, flags)
            else:
                K0 = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1.0]])
                out = _fisheye_once(obj, obs, size, flags | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS, K0)
        except cv2.error as err:
            if first_err is None:
                first_err = err
            if f0 is None and _FISHEYE_VIEW.search(str(err)):
                raise  # a named ill-conditioned view: the caller drops it
            continue
        if best is None or out[0] < best[0]:
            best = out
        if best[0] <= good_rms_px:
            break
    if best is None:
        raise first_err
    return best, starts


def _widest_first(active, obs, size):
    """The view indices ordered by how far their points reach from the image centre, widest first."""
    c = (np.asarray(size, float) - 1) / 2
    reach = {i: float(np.max(np.linalg.norm(obs[i] - c, axis=1))) for i in active}
    return sorted(active, key=lambda i: -reach[i])


def _calib_fisheye(names, obj, obs, size, min_views, good_rms_px=1.0):
    """cv2.fisheye.calibrate, dropping the views that make it fail, each named with the reason.

    A start that fails or lands above ``good_rms_px`` (a local minimum) is retried from several
    focal lengths (``CALIB_USE_INTRINSIC_GUESS``) and the best solution is kept. A view named by
    OpenCV's condition check (``CALIB_CHECK_COND``) is dropped; a failure that names no view is
    pinned on the view whose removal lets the solver succeed.
    """
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_CHECK_COND | cv2.fisheye.CALIB_FIX_SKEW
    active = list(range(len(obs)))
    rejected = []
    attempts = 0
    starts = 0
    while True:
        if len(active) < min_views:
            raise CalibrationError(
                f"fisheye calibration needs at least {min_views} good views; {len(active)} left after "
                f"dropping {len(rejected)} that made OpenCV's solver fail ("
                + "; ".join(f"{r['view']}: {r['reason']}" for r in rejected) + ")")
        attempts += 1
        try:
            (rms, K, D, rvecs, tvecs), n = _fisheye_multistart(obj, [obs[i] for i in active], size, flags,
                                                               good_rms_px)
            starts += n
            if rms > good_rms_px and len(active) > min_views:
                # the solver "succeeded" far from a fit: is one view dragging it off?
                trials = []
                for i in _widest_first(active, obs, size):
                    try:
                        (r_i, *_), _ = _fisheye_multistart(obj, [obs[j] for j in active if j != i], size, flags,
                                                           good_rms_px)
                    except cv2.error:
                        continue
                    trials.append((r_i, i))
                    if r_i <= good_rms_px:  # found it (widest views are tried first)
                        break
                if trials:
                    r_best, i_best = min(trials)
                    if r_best <= good_rms_px or r_best < rms / 3:
                        rejected.append({"view": names[i_best], "reason": (
                            f"OpenCV's fisheye solver diverges with it (RMS {rms:.3g} px with it, "
                            f"{r_best:.3g} px without)")})
                        active.remove(i_best)
                        continue
            break
        except cv2.error as err:
            m = _FISHEYE_VIEW.search(str(err))
            if m and int(m.group(1)) < len(active):
                bad = active[int(m.group(1))]
                rejected.append({"view": names[bad], "reason": "ill-conditioned for OpenCV's fisheye solver "
                                                               "(CALIB_CHECK_COND)"})
                active.remove(bad)
                continue
            # a failure that names no view: find the view whose removal lets the solver succeed,
            # trying first the views that reach furthest from the image centre (the usual culprits)
            culprit = None
            for i in _widest_first(active, obs, size):
                trial = [j for j in active if j != i]
                if len(trial) < min_views:
                    break
                try:
                    _fisheye_multistart(obj, [obs[j] for j in trial], size, flags, good_rms_px)
                    culprit = i
                    break
                except cv2.error:
                    continue
            if culprit is None:
                raise CalibrationError(f"OpenCV's fisheye solver failed on every subset tried: {_short(err)}") from None
            rejected.append({"view": names[culprit], "reason": f"OpenCV's fisheye solver fails with it: {_short(err)}"})
            active.remove(culprit)
    params = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *D.ravel()[:4]])
    poses = np.array([T_from_rvec_tvec(np.ravel(r), np.ravel(t)) for r, t in zip(rvecs, tvecs)])
    info = {"solver": "cv2.fisheye.calibrate", "flags": int(flags), "opencv_rms_px": float(rms), "attempts": attempts,
            "starts": starts}
    return params, poses, active, rejected, info


def _fit_omnidir_from_fisheye(params_fe, theta_max, n_poly=3):
    """Normalised Scaramuzza polynomial that matches a Kannala-Brandt model up to theta_max (least squares)."""
    k = params_fe[4:8]
    th = np.linspace(1e-3, max(theta_max, 0.2), 200)
    rho = th * (1 + k[0] * th ** 2 + k[1] * th ** 4 + k[2] * th ** 6 + k[3] * th ** 8)
    g = rho / np.tan(th)
    A = np.column_stack([rho ** p for p in range(2, 2 + n_poly)])
    b, *_ = np.linalg.lstsq(A, g - 1.0, rcond=None)
    return np.concatenate([params_fe[:4], b])


def _pose_from_rays(cam: CameraModel, obj: np.ndarray, pts: np.ndarray):
    """Board pose T_C_B (4, 4) from detections through a (rough) model: PnP on the rays, or None."""
    rays, ok = cam.unproject(pts)
    ok = ok & (np.nan_to_num(rays[:, 2]) > 0.2)
    if ok.sum() < 6:
        return None
    xy = rays[ok, :2] / rays[ok, 2:3]
    good, rvec, tvec = cv2.solvePnP(obj[ok], xy, np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
    if not good:
        return None
    return T_from_rvec_tvec(rvec.ravel(), tvec.ravel())


def _bundle_refine(model, obj, obs, size, params0, poses0, max_nfev=200):
    """Our least squares over intrinsics and per-view poses (analytic Jacobian), from a start."""
    from scipy.optimize import least_squares

    V, n = obs.shape[:2]
    P = len(params0)
    w, h = size
    tv0 = np.array([T[:3, 3] for T in poses0])
    R0 = poses0[:, :3, :3]

    def unpack(x):
        from cabletrack.geometry import R_from_rvec

        params = x[:P]
        dw = x[P:].reshape(V, 6)
        T = np.tile(np.eye(4), (V, 1, 1))
        T[:, :3, :3] = R_from_rvec(dw[:, :3]) @ R0
        T[:, :3, 3] = tv0 + dw[:, 3:]
        return params, dw, T

    def fun(x):
        params, _, T = unpack(x)
        cam = camera_from_parameters(model, params, w, h)
        p_C = np.einsum("vij,nj->vni", T[:, :3, :3], obj) + T[:, None, :3, 3]
        uv, valid = cam.project_camera(p_C)
        r = uv - obs
        return np.where(valid[..., None], r, 1e3).ravel()

    def jac(x):
        params, dw, T = unpack(x)
        cam = camera_from_parameters(model, params, w, h)
        _, valid, Ji, Jx = _residuals_and_jacobian(cam, model, obj, obs, T)
        Jx = Jx.copy()
        Jx[..., :3] = Jx[..., :3] @ left_jacobian_so3(dw[:, :3])[:, None]
        J = np.zeros((V, n, 2, P + 6 * V))
        J[..., :P] = Ji
        for v in range(V):
            J[v, :, :, P + 6 * v: P + 6 * v + 6] = Jx[v]
        J = np.where(valid[..., None, None], J, 0.0)
        return np.nan_to_num(J.reshape(2 * V * n, -1))

    x0 = np.concatenate([params0, np.zeros(6 * V)])
    sol = least_squares(fun, x0, jac=jac, method="lm", x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14,
                        max_nfev=max_nfev)
    params, _, T = unpack(sol.x)
    info = {"solver": "scipy.optimize.least_squares (Levenberg-Marquardt), analytic Jacobian", "nfev": int(sol.nfev),
            "njev": int(sol.njev or 0), "cost": float(sol.cost), "status": int(sol.status), "message": sol.message}
    return params, T, info


@dataclass
class IntrinsicInfo:
    """How an intrinsic calibration went (the second of ``calibrate_intrinsics``'s ``(result, info)``).

    iterations: function evaluations of the last solver (0 where OpenCV does not say); cost: half
    the sum of squared residuals of the views used [px^2]; stop: why the last solver stopped;
    time_s [s]; solver: the last solver's name; views_used, views_rejected: counts.
    """

    iterations: int
    cost: float
    stop: str
    time_s: float
    solver: str = ""
    views_used: int = 0
    views_rejected: int = 0


def calibrate_intrinsics(views: Sequence[View], board: Board, model: str, image_size: tuple[int, int], *,
                         name: str = "camera", min_views: int | None = None, reject_outlier_views: bool = True,
                         cross_validate: bool = True,
                         rejected: Sequence[dict] = ()) -> tuple[IntrinsicResult, IntrinsicInfo]:
    """Calibrate one camera from detected views: ``(IntrinsicResult, IntrinsicInfo)``.

    views : detected board points per image (``detect_views``)
    model : 'pinhole' (5 coefficients) | 'pinhole8' (rational, 8) | 'fisheye' | 'omnidir'
    image_size : (width, height) [px]
    min_views : fewest usable views accepted (default 3 for pinhole, 4 otherwise)
    reject_outlier_views : drop, once, views whose RMS exceeds 3 x the median and 0.5 px
    cross_validate : calibrate two disjoint halves and compare them (needs 2 x min_views views)
    rejected : records of views already rejected upstream (detection), carried into the result

    The result's ``info`` dict is the solvers' record written into the camera file; the returned
    ``IntrinsicInfo`` says how the solve went. Raises CalibrationError (too few views, solver
    failure that no view explains, wrong model).
    """
    t0 = time.perf_counter()
    res = _calibrate_intrinsics(views, board, model, image_size, name=name, min_views=min_views,
                                reject_outlier_views=reject_outlier_views, cross_validate=cross_validate,
                                rejected=rejected)
    rec = res.info.get("refinement", res.info)
    n_used = sum(len(r) for r in res.residuals.values())
    cost = 0.5 * float(res.rms_px ** 2 * n_used) if math.isfinite(res.rms_px) else math.inf
    info = IntrinsicInfo(iterations=int(rec.get("nfev", 0)), cost=cost,
                         stop=str(rec.get("message", "converged (OpenCV's termination criteria)")),
                         time_s=time.perf_counter() - t0, solver=str(rec.get("solver", "")),
                         views_used=len(res.views_used), views_rejected=len(res.views_rejected))
    return res, info


def _calibrate_intrinsics(views: Sequence[View], board: Board, model: str, image_size: tuple[int, int], *,
                          name: str = "camera", min_views: int | None = None, reject_outlier_views: bool = True,
                          cross_validate: bool = True, rejected: Sequence[dict] = (),
                          _inner: bool = False) -> IntrinsicResult:
    """The solve of :func:`calibrate_intrinsics` (same parameters); returns the result alone."""
    if model not in CALIBRATION_MODELS:
        raise ValueError(f"unknown calibration model {model!r}; expected one of {CALIBRATION_MODELS}")
    w, h = (int(image_size[0]), int(image_size[1]))
    if w <= 0 or h <= 0:
        raise ValueError(f"image_size must be positive (width, height), got {image_size}")
    min_views = int(min_views or (3 if model.startswith("pinhole") else 4))
    rejected = [dict(r) for r in rejected]
    views = list(views)
    for v in views:
        if np.asarray(v.points_px).shape != (board.n_points, 2):
            raise ValueError(f"view {v.name!r}: expected {board.n_points} x 2 points for the "
                             f"{board.cols} x {board.rows} board, got {np.asarray(v.points_px).shape}")
    # degenerate views (board seen edge-on: the points on a line) carry no pose and break solvers
    keep = []
    for v in views:
        p = np.asarray(v.points_px, dtype=float)
        sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
        if not np.all(np.isfinite(p)) or sv[1] < 1e-3 * max(sv[0], 1e-12) or sv[0] < 1e-6:
            rejected.append({"view": v.name, "reason": "degenerate view: the points lie on a line (board seen "
                                                       "edge-on) or are not finite"})
        else:
            keep.append(v)
    views = keep
    if len(views) < min_views:
        raise CalibrationError(f"too few good views: {len(views)} with the pattern found "
                               f"({len(rejected)} rejected), at least {min_views} needed for model {model!r}")
    names = [v.name for v in views]
    obs = np.array([v.points_px for v in views], dtype=float)
    obj = board.object_points()
    info: dict[str, Any] = {}
    if model.startswith("pinhole"):
        params, std_cv, poses, info, _ = _calib_pinhole(model, obj, obs, (w, h))
        active = list(range(len(views)))
        if model == "pinhole8":
            # the rational model's k1..k3 and k4..k6 nearly cancel (a long flat valley) and OpenCV's
            # Levenberg-Marquardt stops before its end: polish with our own least squares
            params_cv = params
            params, poses, info_r = _bundle_refine(model, obj, obs, (w, h), params, poses)
            info = {**info, "refinement": info_r, "opencv_parameters": params_cv.tolist()}
    else:
        params_fe, poses, active, rej, info_fe = _calib_fisheye(names, obj, obs, (w, h), min_views)
        rejected += rej
        if model == "fisheye":
            params, info = params_fe, info_fe
        else:
            cam_fe = camera_from_parameters("fisheye", params_fe, w, h)
            rays, ok = cam_fe.unproject(obs[active].reshape(-1, 2))
            tmax = float(np.nanmax(np.arccos(np.clip(rays[ok, 2], -1, 1)))) if ok.any() else 1.0
            p0 = _fit_omnidir_from_fisheye(params_fe, tmax)
            # views that only OpenCV's fisheye initialisation could not take: pose from PnP on rays
            cam0 = camera_from_parameters("omnidir", p0, w, h)
            back = []
            for r in list(rej):
                i = names.index(r["view"])
                T0 = _pose_from_rays(cam0, obj, obs[i])
                if T0 is not None:
                    back.append(i)
                    poses = np.concatenate([poses, T0[None]])
                    rejected.remove(r)
            active = active + back
            params, poses, info = _bundle_refine("omnidir", obj, obs[active], (w, h), p0, poses)
            info["initialisation"] = {**info_fe, "views_restored": [names[i] for i in back]}
    cam = camera_from_parameters(model, params, w, h, name=name)
    used = [names[i] for i in active]
    obs_u = obs[active]
    r, valid, _, _ = _residuals_and_jacobian(cam, model, obj, obs_u, poses)
    with np.errstate(invalid="ignore"):
        per_view = np.sqrt(np.mean(np.where(valid, np.sum(r ** 2, axis=-1), np.inf), axis=1))
    rms = float(np.sqrt(np.mean(np.sum(r ** 2, axis=-1)))) if valid.all() else math.inf
    # outlier views: recalibrate once without them
    if reject_outlier_views and not _inner and len(used) > min_views:
        med = float(np.median(per_view))
        out = [i for i, e in enumerate(per_view) if e > 3 * med and e > 0.5]
        if out and len(used) - len(out) >= min_views:
            keep = [views[active[i]] for i in range(len(active)) if i not in out]
            more = [{"view": used[i], "reason": f"outlier view: RMS {per_view[i]:.3f} px > 3 x median "
                                               f"{med:.3f} px" if np.isfinite(per_view[i]) else
                     "outlier view: the solution puts some of its points outside the model's valid field"}
                    for i in out]
            return _calibrate_intrinsics(keep, board, model, (w, h), name=name, min_views=min_views,
                                         reject_outlier_views=False, cross_validate=cross_validate,
                                         rejected=rejected + more)
    if not valid.all():
        raise CalibrationError(f"the {model} solution puts {int((~valid).sum())} detected points outside its "
                               "valid field: the calibration diverged (is the model right for this lens? "
                               "wide-angle lenses need 'fisheye' or 'omnidir')")
    if model == "pinhole":
        std = std_cv
        try:
            cov, _ = intrinsic_covariance(cam, model, board, obs_u, poses)
        except (CalibrationError, np.linalg.LinAlgError):
            cov = None
    else:
        try:
            cov, _ = intrinsic_covariance(cam, model, board, obs_u, poses)
            std = np.sqrt(np.diag(cov))
        except np.linalg.LinAlgError:
            cov, std = None, np.full(len(params), np.nan)
    result = IntrinsicResult(
        camera=cam, model=model, rms_px=rms, per_view_rms_px=dict(zip(used, per_view.tolist())),
        parameter_names=list(PARAMETER_NAMES[model]), parameters=np.asarray(params, float), std=np.asarray(std, float),
        covariance=cov, views_used=used, views_rejected=rejected,
        poses=dict(zip(used, poses)), observations=dict(zip(used, obs_u)), residuals=dict(zip(used, r)),
        info={**info, "min_views": min_views, "n_points_per_view": board.n_points})
    if cov is not None and not _inner:
        result.projection_uncertainty = projection_uncertainty_map(result)
    if cross_validate and not _inner:
        result.cross_validation = _cross_validate(result, board, model, min_views)
    return result


def _cross_validate(result: IntrinsicResult, board: Board, model: str, min_views: int) -> dict[str, Any]:
    used = result.views_used
    if len(used) < 2 * min_views:
        return {"done": False, "reason": f"needs {2 * min_views} views for two halves of {min_views}, "
                                         f"has {len(used)}"}
    halves = [used[0::2], used[1::2]]
    cams = []
    for half in halves:
        vs = [View(nm, result.observations[nm]) for nm in half]
        try:
            res = _calibrate_intrinsics(vs, board, model, result.camera.image_size, min_views=min_views,
                                        reject_outlier_views=False, cross_validate=False, _inner=True)
        except CalibrationError as err:
            return {"done": False, "reason": f"a half failed to calibrate: {err}"}
        cams.append(res.camera)
    return {"done": True, "halves": halves, **compare_projections(cams[0], cams[1], result.observations.values())}

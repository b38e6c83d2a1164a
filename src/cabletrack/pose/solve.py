"""The receiver's 6-DOF pose from identified LED blobs in any subset of cameras, at once.

The LEDs' positions ``p_R`` in the receiver frame are known. For a pose ``T_W_R`` they map to the
world, ``p_W = R p_R + t``, and project through every camera that saw them (with its distortion,
``CameraModel.project``). The pose minimises the robust sum of squared, sigma-normalised
reprojection errors over all cameras together (no correspondence between cameras is needed):

    min_{T_W_R}  sum_i rho(|(u_i - pi_c(i)(T_W_R p_R,l(i))) / sigma_i|^2)

by Levenberg-Marquardt on SE(3) with the perturbation of docs/conventions.md,
``R = exp([dr]x) R_hat``, ``t = t_hat + dt``, so that d p_W / d(dr, dt) = [-[R_hat p_R]x, I]
and the analytic Jacobian of a residual is ``J_point @ [-[R p_R]x, I]`` [1, sec. 7.1]. The robust
loss is applied by iteratively reweighted least squares (Huber or Cauchy weights [2]); after
convergence, gross outliers are removed and the pose is polished by plain Gauss-Newton on the
inliers, so the covariance ``(J^T Sigma^-1 J)^-1`` and the chi-square test refer to the Gaussian model
of the pixel noise.

Validity (``PoseResult.valid``, ``reason``): at least 4 inlier LED observations; the information
matrix well conditioned once rotation is scaled by the LED spread (degenerate geometry otherwise);
the sum of squared normalised residuals below the chi-square quantile ``1 - alpha`` with ``2 n - 6``
degrees of freedom (residuals too high: wrong identification, wrong calibration, wrong sigma).

References
----------
[1] J.-L. Blanco-Claraco, "A tutorial on SE(3) transformation parameterizations and on-manifold
    optimization", arXiv:2103.15980, 2021.
[2] P. J. Huber, "Robust Statistics", Wiley, 1981; Z. Zhang, "Parameter estimation techniques: a
    tutorial with application to conic fitting", Image and Vision Computing 15(1), 59-76, 1997.
[3] R. Hartley and A. Zisserman, "Multiple View Geometry in Computer Vision", 2nd ed., Cambridge
    University Press, 2004, sec. 5.2 (covariance of an ML estimate) and A6 (Levenberg-Marquardt).
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.stats import chi2 as _chi2

from cabletrack.geometry.robust import robust_loss
from cabletrack.geometry.so3 import exp_so3
from cabletrack.geometry.transforms import quat_xyzw_from_R, rvec_from_R, skew
from cabletrack.camera import camera_set

LOSSES = ("huber", "cauchy", "linear")
_log = logging.getLogger(__name__)
_OUTLIER_SIGMA = math.sqrt(float(_chi2.ppf(1 - 1e-4, 2)))  # 0.9999 quantile of chi with 2 dof


@functools.lru_cache(maxsize=4096)
def chi2_threshold(alpha: float, dof: int) -> float:
    """The chi-square quantile ``1 - alpha`` with ``dof`` degrees of freedom (cached)."""
    return float(_chi2.ppf(1 - alpha, dof))


@dataclass
class PoseResult:
    """A receiver pose estimate.

    Attributes
    ----------
    T_W_R : (4, 4) receiver pose [m]; NaN when no estimate could be made.
    covariance : (6, 6) over (rotation vector [rad], translation [m]), left perturbation in W, from
        the pixel sigmas only (calibration errors not included) [rad^2, rad m, m^2].
    valid : whether the pose passed every check; ``reason`` says why not ("" when valid).
    camera_index, led_index : (n,) the observation each residual belongs to.
    residuals_px : (n, 2) observed minus predicted pixel [px] (NaN where not projectable).
    inlier : (n,) bool, observations used in the final estimate.
    """

    T_W_R: np.ndarray
    covariance: np.ndarray
    valid: bool
    reason: str
    camera_index: np.ndarray
    led_index: np.ndarray
    residuals_px: np.ndarray
    inlier: np.ndarray
    cameras_used: int = 0
    leds_used: int = 0
    rms_px: float = float("nan")
    chi2: float = float("nan")
    dof: int = 0
    blob_index: np.ndarray | None = None

    @property
    def position_m(self) -> np.ndarray:
        return self.T_W_R[:3, 3]

    @property
    def axis(self) -> np.ndarray:
        """(3,) the receiver axis +z_R in W."""
        return self.T_W_R[:3, 2]

    @property
    def position_sigma_m(self) -> np.ndarray:
        """(3,) standard deviations of x, y, z [m]."""
        return np.sqrt(np.diag(self.covariance)[3:])

    @classmethod
    def invalid(cls, reason: str, n: int = 0, T_W_R=None) -> "PoseResult":
        T = np.full((4, 4), np.nan) if T_W_R is None else np.asarray(T_W_R, float)
        return cls(T_W_R=T, covariance=np.full((6, 6), np.nan), valid=False, reason=reason,
                   camera_index=np.zeros(n, int), led_index=np.zeros(n, int),
                   residuals_px=np.full((n, 2), np.nan), inlier=np.zeros(n, bool))

    def to_json(self) -> dict:
        """The pose result document of DESIGN.md ('Files that users exchange')."""
        ok = bool(np.all(np.isfinite(self.T_W_R)))
        R = self.T_W_R[:3, :3]
        doc = {
            "valid": bool(self.valid),
            "position_m": self.T_W_R[:3, 3].tolist() if ok else None,
            "quaternion_xyzw": quat_xyzw_from_R(R).tolist() if ok else None,
            "rotation_matrix": R.tolist() if ok else None,
            "covariance": self.covariance.tolist() if np.all(np.isfinite(self.covariance)) else None,
            "cameras_used": int(self.cameras_used),
            "leds_used": int(self.leds_used),
            "rms_px": float(self.rms_px) if math.isfinite(self.rms_px) else None,
        }
        if not self.valid:
            doc["reason"] = self.reason
        return doc


@dataclass
class SolveInfo:
    """How the solve went: iterations, final cost, why it stopped, time [s], the checks' numbers."""

    iterations: int = 0
    cost: float = float("nan")
    stop: str = ""
    time_s: float = 0.0
    outliers: int = 0
    condition: float = float("nan")
    chi2_threshold: float = float("nan")
    extra: dict = field(default_factory=dict)


class _Problem:
    """Residuals and Jacobians of a set of identified observations, grouped by camera."""

    def __init__(self, cameras, led_positions_R, camera_index, led_index, uv, sigma):
        self.cameras = cameras
        self.P = led_positions_R[led_index]            # (n, 3)
        self.uv = uv
        self.sigma = sigma
        self.ci = camera_index
        self.proj = camera_set(cameras)

    def evaluate(self, R, t, jac=True):
        RP = self.P @ R.T                             # (n, 3) lever arms in W
        pW = RP + t
        if jac:
            pred, valid, Jp = self.proj.project(self.ci, pW, jacobian=True)
            a = RP
            J = np.empty((len(pW), 2, 6))
            # d p_W / d dr = -[a]x, so d p_W / d dr_k = e_k x a
            J[:, :, 0] = Jp[:, :, 2] * a[:, None, 1] - Jp[:, :, 1] * a[:, None, 2]
            J[:, :, 1] = Jp[:, :, 0] * a[:, None, 2] - Jp[:, :, 2] * a[:, None, 0]
            J[:, :, 2] = Jp[:, :, 1] * a[:, None, 0] - Jp[:, :, 0] * a[:, None, 1]
            J[:, :, 3:] = Jp
        else:
            pred, valid = self.proj.project(self.ci, pW)
            J = None
        r = (self.uv - pred) / self.sigma[:, None]     # normalised residual (n, 2)
        if jac:
            J = J / self.sigma[:, None, None]
        return r, valid, J


_LEVERS: dict = {}


def _lever(P_all: np.ndarray) -> float:
    """RMS distance [m] of the LEDs from their centroid (cached by the layout's bytes)."""
    key = P_all.tobytes()
    v = _LEVERS.get(key)
    if v is None:
        if len(_LEVERS) > 64:
            _LEVERS.clear()
        v = _LEVERS[key] = float(np.sqrt(np.mean(np.sum((P_all - P_all.mean(0)) ** 2, axis=1)))) or 1.0
    return v


def information_matrix(J: np.ndarray, weights=None) -> np.ndarray:
    """``J^T W J`` (6, 6) from normalised Jacobians (n, 2, 6) and per-observation weights (n,)."""
    Jf = J if weights is None else J * np.sqrt(weights)[:, None, None]
    Jf = Jf.reshape(-1, 6)
    return Jf.T @ Jf


def scaled_condition(H: np.ndarray, lever_m: float) -> float:
    """Condition number of the information matrix with rotation scaled by ``lever_m`` [m]."""
    d = np.array([1.0 / lever_m] * 3 + [1.0] * 3)
    ev = np.linalg.eigvalsh(H * d[:, None] * d[None, :])
    if ev[0] <= 0:
        return float("inf")
    return float(ev[-1] / ev[0])


def solve_pose(cameras: Sequence, led_positions_R, camera_index, led_index, uv, sigma_px,
               T_W_R_init, *, loss: str = "huber", loss_scale: float = 3.0,
               outlier_sigma: float | None = None, max_iterations: int = 30, alpha: float = 1e-3,
               max_condition: float = 1e7, min_observations: int = 4,
               camera_pose_sigma=None) -> tuple[PoseResult, SolveInfo]:
    """Pose of the receiver from identified LED observations in any subset of cameras.

    Parameters
    ----------
    cameras : sequence of ``cabletrack.camera.CameraModel`` (indexed by ``camera_index``).
    led_positions_R : (m, 3) LED positions in R [m].
    camera_index, led_index : (n,) int, camera and LED of each observation.
    uv : (n, 2) observed blob centres [px].
    sigma_px : (n,) or scalar, centroid standard deviation per axis [px].
    T_W_R_init : (4, 4) starting pose.
    loss : "huber" (default), "cauchy" or "linear"; ``loss_scale`` its threshold in sigmas.
    outlier_sigma : normalised residual norm above which an observation is dropped before the
        final polish; default the 0.9999 quantile of chi with 2 degrees of freedom (4.29).
    alpha : false-alarm probability of the chi-square residual test.
    max_condition : largest scaled condition number of the information matrix (see
        ``scaled_condition``) accepted as non-degenerate.
    camera_pose_sigma : optional (rotation [rad], position [m]) standard deviations per axis of
        every camera's calibrated orientation (about its centre) and centre; their effect is
        propagated into the covariance, ``H^-1 B Sigma_cam B^T H^-1`` with ``B = J^T J_cam``
        summed over independent cameras. Default None: pixel noise only.

    Returns
    -------
    (PoseResult, SolveInfo)
    """
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")
    t_start = time.perf_counter()
    res, info = _solve_pose(cameras, led_positions_R, camera_index, led_index, uv, sigma_px, T_W_R_init, loss,
                            loss_scale, outlier_sigma, max_iterations, alpha, max_condition, min_observations,
                            camera_pose_sigma)
    info.time_s = time.perf_counter() - t_start
    return res, info


def _solve_pose(cameras, led_positions_R, camera_index, led_index, uv, sigma_px, T_W_R_init, loss, loss_scale,
                outlier_sigma, max_iterations, alpha, max_condition, min_observations, camera_pose_sigma):
    P_all = np.asarray(led_positions_R, float)
    ci = np.asarray(camera_index, int).reshape(-1)
    li = np.asarray(led_index, int).reshape(-1)
    uv = np.ascontiguousarray(np.asarray(uv, float).reshape(-1, 2))
    n = len(uv)
    if not (len(ci) == len(li) == n):
        raise ValueError(f"camera_index ({len(ci)}), led_index ({len(li)}) and uv ({n}) must have the same length")
    sp = np.asarray(sigma_px, float)
    if sp.ndim == 0 and sp > 0:
        sigma = np.full(n, float(sp))
    else:
        sigma = np.broadcast_to(sp, (n,)).astype(float)
    if n and (ci.min() < 0 or ci.max() >= len(cameras)):
        raise ValueError(f"camera_index must be in [0, {len(cameras)}), got {ci.min()}..{ci.max()}")
    if n and (li.min() < 0 or li.max() >= len(P_all)):
        raise ValueError(f"led_index must be in [0, {len(P_all)}), got {li.min()}..{li.max()}")
    if sp.ndim and np.any(~(sigma > 0)) or sp.ndim == 0 and not sp > 0:
        raise ValueError("sigma_px must be positive")
    if outlier_sigma is None:
        outlier_sigma = _OUTLIER_SIGMA
    info = SolveInfo()
    T0 = np.asarray(T_W_R_init, float)
    if n < min_observations:
        res = PoseResult.invalid(f"too few LEDs: {n} observations (need {min_observations})", n, T0)
        res.camera_index, res.led_index = ci, li
        info.stop = "too few observations"
        return res, info
    lever = _lever(P_all)
    proj = camera_set(cameras)
    pin = proj.pinhole_arrays()
    if pin is not None and camera_pose_sigma is None:
        return _solve_pinhole(pin, len(cameras), P_all, ci, li, uv, sigma, T0, loss, loss_scale, outlier_sigma,
                              max_iterations, alpha, max_condition, min_observations, lever)
    prob = _Problem(cameras, P_all, ci, li, uv, sigma) if pin is None else None
    R, t = T0[:3, :3].copy(), T0[:3, 3].copy()

    def cost_weights(r, valid, mask, robust):
        """The (robust) cost and the IRLS weights of the observations in ``mask`` that project."""
        use = valid & mask
        s2 = np.where(use, np.sum(np.nan_to_num(r) ** 2, axis=1), 0.0)
        rho, w = robust_loss(s2, loss if robust else "linear", loss_scale)
        return float(np.sum(np.where(use, rho, 0.0))), np.where(use, w, 0.0)

    def lm(R, t, mask, robust, iters):
        lam = 1e-6
        r, valid, J = prob.evaluate(R, t)
        cost, w = cost_weights(r, valid, mask, robust)
        it, stop = 0, "max iterations"
        for it in range(1, iters + 1):
            rr = np.nan_to_num(r) * np.sqrt(w)[:, None]
            Jw = np.nan_to_num(J) * np.sqrt(w)[:, None, None]
            Jf = Jw.reshape(-1, 6)
            H = Jf.T @ Jf
            g = Jf.T @ rr.reshape(-1)
            improved = False
            for _ in range(24):
                A = H + lam * np.diag(np.diag(H) + 1e-12)
                try:
                    dx = np.linalg.solve(A, g)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
                R1, t1 = exp_so3(dx[:3]) @ R, t + dx[3:]
                r1, valid1, J1 = prob.evaluate(R1, t1)
                c1, w1 = cost_weights(r1, valid1, mask, robust)
                if c1 <= cost and np.sum(valid1 & mask) >= np.sum(valid & mask):
                    improved = True
                    rel = (cost - c1) / max(cost, 1e-300)
                    cost_drop = cost - c1
                    _log.debug("lm %d: cost %.6g -> %.6g, lam %.1e", it, cost, c1, lam)
                    R, t, r, valid, J, w, cost = R1, t1, r1, valid1, J1, w1, c1
                    lam = max(lam / 10, 1e-12)
                    break
                lam *= 10
            step = float(np.linalg.norm(dx[:3]) * lever + np.linalg.norm(dx[3:])) if improved else 0.0
            if not improved:
                stop = "no decrease"
                break
            # a drop of the cost below 0.005 (sigma-normalised squares): the last step was below 0.07
            # sigma, and Gauss-Newton's next one would be far smaller still
            if step < 1e-8 or rel < 1e-7 or cost_drop < 0.005:
                stop = "converged"
                break
        return R, t, r, valid, J, w, cost, it, stop

    H = cond = cov = None
    if pin is not None:
        # the same loop, outlier cut and polish, compiled (pose/kernels.py): the cameras are all pinholes
        from cabletrack.pose.kernels import LOSS_CODES, STOP_NAMES, solve_pinhole

        R, t, r, valid, J, inl, its, stop, stop2, H, cond, cov = solve_pinhole(
            *pin, np.ascontiguousarray(P_all[li]), uv, sigma, np.ascontiguousarray(ci), R, t, LOSS_CODES[loss],
            float(loss_scale), int(max_iterations), lever, float(outlier_sigma), float(max_condition))
        info.iterations = int(its)
        info.stop = STOP_NAMES[stop2] if stop2 > 0 else STOP_NAMES[stop]
    else:
        mask = np.ones(n, bool)
        R, t, r, valid, J, w, cost, it1, stop = lm(R, t, mask, loss != "linear", max_iterations)
        # (NaN residuals, where not projectable, compare False: neither inliers nor within 2 scales)
        s = np.hypot(r[:, 0], r[:, 1])
        inl = valid & (s <= outlier_sigma)
        it2, stop2 = 0, stop
        if loss != "linear" and not (inl.all() and (s <= 2 * loss_scale).all()):
            # outliers dropped or robust weights well below 1: polish by plain least squares on the inliers
            R, t, r, valid, J, w, cost, it2, stop2 = lm(R, t, inl, False, 10)
            s = np.hypot(r[:, 0], r[:, 1])
            inl = valid & (s <= outlier_sigma)
        info.iterations = it1 + it2
        info.stop = stop2 if stop2 != "max iterations" else stop
    info.outliers = int(n - inl.sum())

    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    n_in = int(inl.sum())
    res_px = r * sigma[:, None]
    res = PoseResult(T_W_R=T, covariance=np.full((6, 6), np.nan), valid=False, reason="",
                     camera_index=ci, led_index=li, residuals_px=res_px, inlier=inl)
    res.cameras_used = int(np.count_nonzero(np.bincount(ci[inl]))) if n_in else 0
    res.leds_used = int(np.count_nonzero(np.bincount(li[inl]))) if n_in else 0
    if n_in:
        res.rms_px = float(np.sqrt(np.mean(np.sum(res_px[inl] ** 2, axis=1))))
    chi2v = float(np.sum(r[inl] ** 2)) if n_in else float("nan")
    dof = 2 * n_in - 6
    res.chi2, res.dof = chi2v, dof
    info.cost = chi2v
    if not np.all(np.isfinite(T)):
        res.reason = "the solve diverged"
        return res, info
    if H is None:
        Jin = J[inl].reshape(-1, 6)  # inliers project: finite
        H = Jin.T @ Jin if n_in else np.zeros((6, 6))
        cond = scaled_condition(H, lever)
    info.condition = cond = float(cond)
    if n_in < min_observations:
        res.reason = f"too few LEDs: {n_in} inlier observations of {n} (need {min_observations})"
        return res, info
    if not cond < max_condition:
        res.reason = f"degenerate geometry: scaled condition number {cond:.3g} > {max_condition:.3g}"
        return res, info
    res.covariance = np.linalg.inv(H) if cov is None else cov
    if camera_pose_sigma is not None:
        add, var_cal = _calibration_covariance(cameras, P_all, ci[inl], li[inl], sigma[inl], np.nan_to_num(J[inl]),
                                               T, res.covariance, camera_pose_sigma)
        res.covariance = res.covariance + add
        # the residual test uses each residual's marginal variance, pixel noise plus calibration
        chi2v = float(np.sum(res_px[inl] ** 2 / (sigma[inl, None] ** 2 + var_cal)))
        res.chi2 = info.cost = chi2v
    thr = chi2_threshold(float(alpha), int(dof)) if dof > 0 else float("inf")
    info.chi2_threshold = thr
    if dof > 0 and chi2v > thr:
        res.reason = (f"residuals too high: chi-square {chi2v:.1f} > {thr:.1f} ({dof} degrees of freedom, "
                      f"rms {res.rms_px:.2f} px)")
        return res, info
    if n_in < 0.5 * n:
        res.reason = f"too many outliers: {n - n_in} of {n} observations"
        return res, info
    res.valid = True
    return res, info


def solve_checked(cameras, P_all, ci, li, uv, sigma, T0, *, loss="huber", loss_scale=3.0, outlier_sigma=None,
                  max_iterations=30, alpha=1e-3, max_condition=1e7, min_observations=4,
                  camera_pose_sigma=None) -> tuple[PoseResult, SolveInfo]:
    """``solve_pose`` for callers whose inputs are already well formed (the identification's own
    arrays: int indices in range, float (n, 2) uv, positive (n,) sigma): the compiled path without
    the input checks, which cost more than the solve itself at 8 cameras x 32 LEDs."""
    pin = camera_set(cameras).pinhole_arrays() if camera_pose_sigma is None else None
    if pin is None or len(uv) < min_observations or loss not in LOSSES:
        return solve_pose(cameras, P_all, ci, li, uv, sigma, T0, loss=loss, loss_scale=loss_scale,
                          outlier_sigma=outlier_sigma, max_iterations=max_iterations, alpha=alpha,
                          max_condition=max_condition, min_observations=min_observations,
                          camera_pose_sigma=camera_pose_sigma)
    t_start = time.perf_counter()
    res, info = _solve_pinhole(pin, len(cameras), P_all, ci, li, uv, sigma, T0, loss, loss_scale,
                               _OUTLIER_SIGMA if outlier_sigma is None else outlier_sigma, max_iterations, alpha,
                               max_condition, min_observations, _lever(P_all))
    info.time_s = time.perf_counter() - t_start
    return res, info


def _solve_pinhole(pin, n_cameras, P_all, ci, li, uv, sigma, T0, loss, loss_scale, outlier_sigma, max_iterations,
                   alpha, max_condition, min_observations, lever):
    """``_solve_pose`` for pinhole cameras without calibration errors: the estimate, the outlier
    cut, the covariance and the inliers' figures compiled (pose/kernels.py), the checks here."""
    from cabletrack.pose.kernels import LOSS_CODES, STOP_NAMES, inlier_summary, solve_pinhole

    n = len(uv)
    R, t, r, valid, J, inl, its, stop, stop2, H, cond, cov = solve_pinhole(
        *pin, np.ascontiguousarray(P_all[li]), uv, sigma, ci, np.ascontiguousarray(T0[:3, :3]),
        np.ascontiguousarray(T0[:3, 3]), LOSS_CODES[loss], float(loss_scale), int(max_iterations), lever,
        float(outlier_sigma), float(max_condition))
    n_in, n_cam, n_led, rms, chi2v = inlier_summary(r, sigma, inl, ci, li, n_cameras, len(P_all))
    info = SolveInfo(iterations=int(its), stop=STOP_NAMES[stop2] if stop2 > 0 else STOP_NAMES[stop],
                     outliers=int(n - n_in), cost=chi2v)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    dof = 2 * n_in - 6
    res = PoseResult(T_W_R=T, covariance=_NAN66.copy(), valid=False, reason="", camera_index=ci, led_index=li,
                     residuals_px=r * sigma[:, None], inlier=inl, cameras_used=int(n_cam), leds_used=int(n_led),
                     rms_px=rms, chi2=chi2v, dof=dof)
    if not (math.isfinite(R.sum()) and math.isfinite(t.sum())):
        res.reason = "the solve diverged"
        return res, info
    _check(res, info, n, n_in, float(cond), cov, alpha, max_condition, min_observations)
    return res, info


_NAN66 = np.full((6, 6), np.nan)


def _check(res, info, n, n_in, cond, cov, alpha, max_condition, min_observations) -> None:
    """The validity checks of ``_solve_pose`` in its order, on a result without calibration errors."""
    info.condition = cond
    if n_in < min_observations:
        res.reason = f"too few LEDs: {n_in} inlier observations of {n} (need {min_observations})"
        return
    if not cond < max_condition:
        res.reason = f"degenerate geometry: scaled condition number {cond:.3g} > {max_condition:.3g}"
        return
    res.covariance = cov
    dof = res.dof
    thr = chi2_threshold(float(alpha), int(dof)) if dof > 0 else float("inf")
    info.chi2_threshold = thr
    if dof > 0 and res.chi2 > thr:
        res.reason = (f"residuals too high: chi-square {res.chi2:.1f} > {thr:.1f} ({dof} degrees of freedom, "
                      f"rms {res.rms_px:.2f} px)")
        return
    if n_in < 0.5 * n:
        res.reason = f"too many outliers: {n - n_in} of {n} observations"
        return
    res.valid = True


def camera_error_jacobians(cameras, p_W, ci, sigma):
    """Per camera c that sees a point: (c, the points' indices, d(prediction)/d(camera's errors) (k, 2, 6)
    whitened by sigma (n,) [px]) over the camera's errors (rotation about its centre, in C [rad]; its
    centre's move in W [m]; true minus calibrated, as sim.twin draws them) at the points p_W (n, 3)."""
    out = []
    for c in np.unique(ci):
        idx = np.flatnonzero(ci == c)
        cam = cameras[c]
        Tc = np.asarray(cam.T_C_W, float)
        Rc, tc = Tc[:3, :3], Tc[:3, 3]
        _, _, _, Jpose = cam.project(p_W[idx], jacobians=True)
        # camera's J_pose is over p_C = exp(dr) R_C_W p_W + t_C_W + dt: a turn about the camera centre
        # has dt = dr x t_C_W, a move of the centre dc has dt = -R_C_W dc
        Jrot = Jpose[:, :, :3] - Jpose[:, :, 3:] @ skew(tc)
        out.append((int(c), idx, np.nan_to_num(np.concatenate([Jrot, -Jpose[:, :, 3:] @ Rc], axis=-1)
                                                / sigma[idx, None, None])))
    return out


def _calibration_covariance(cameras, P_all, ci, li, sigma, J, T, Hinv, camera_pose_sigma) -> np.ndarray:
    sr, sp = (float(x) for x in camera_pose_sigma)
    Sc = np.diag([sr * sr] * 3 + [sp * sp] * 3)
    R, t = T[:3, :3], T[:3, 3]
    add = np.zeros((6, 6))
    var_cal = np.zeros((len(ci), 2))
    for _, idx, Jc in camera_error_jacobians(cameras, P_all[li] @ R.T + t, ci, sigma):
        B = J[idx].reshape(-1, 6).T @ Jc.reshape(-1, 6)
        add += B @ Sc @ B.T
        var_cal[idx] = np.einsum("kij,jl,kil->ki", Jc, Sc, Jc) * sigma[idx, None] ** 2
    return Hinv @ add @ Hinv, var_cal


def crb_covariance(cameras: Sequence, led_positions_R, camera_index, led_index, sigma_px, T_W_R) -> np.ndarray:
    """Cramer-Rao bound (6, 6) of the pose at the true pose: ``(J^T Sigma^-1 J)^-1`` [3, sec. 5.2].

    Same parameters as ``solve_pose``; returns NaN if singular.
    """
    ci = np.asarray(camera_index, int)
    li = np.asarray(led_index, int)
    n = len(ci)
    sigma = np.broadcast_to(np.asarray(sigma_px, float), (n,)).astype(float)
    T = np.asarray(T_W_R, float)
    prob = _Problem(cameras, np.asarray(led_positions_R, float), ci, li, np.zeros((n, 2)), sigma)
    _, valid, J = prob.evaluate(T[:3, :3], T[:3, 3])
    H = information_matrix(np.nan_to_num(J[valid]))
    try:
        return np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.nan)


def pose_error(T_est, T_true) -> dict:
    """Errors of pose estimates (..., 4, 4) against the truth, in the covariance's parameters.

    Returns a dict of arrays: ``e`` (..., 6) = (log(R_est R_true^T), t_est - t_true), ``position_m``
    (...,) norm of the translation error, ``rotation_rad`` (...,) full rotation angle, ``axis_rad``
    (...,) angle between the receiver axes (+z_R), ``spin_rad`` (...,) the rest (about the axis).
    """
    Te, Tt = np.asarray(T_est, float), np.asarray(T_true, float)
    dR = Te[..., :3, :3] @ np.swapaxes(Tt[..., :3, :3], -1, -2)
    er = rvec_from_R(dR)
    et = Te[..., :3, 3] - Tt[..., :3, 3]
    ae, at = Te[..., :3, 2], Tt[..., :3, 2]
    axis = np.arctan2(np.linalg.norm(np.cross(ae, at), axis=-1), np.sum(ae * at, axis=-1))
    rot = np.linalg.norm(er, axis=-1)
    spin = np.abs(np.sum(er * at, axis=-1))
    return {"e": np.concatenate([er, et], axis=-1), "position_m": np.linalg.norm(et, axis=-1),
            "rotation_rad": rot, "axis_rad": axis, "spin_rad": spin}


def nees(e: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared ``e^T P^-1 e`` (...,) for errors (..., 6), P (..., 6, 6)."""
    e = np.asarray(e, float)
    x = np.linalg.solve(covariance, e[..., None])[..., 0]
    return np.sum(e * x, axis=-1)

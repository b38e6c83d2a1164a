"""Accuracy studies of the pose measurement over the working volume and along the year's trajectories.

For each true pose: simulate the blobs (fast mode), estimate the pose by tracking from a perturbed
prior through the cameras as calibrated (exact, or with calibration errors), and compare with the
truth: position error, axis error (the optically relevant orientation), full rotation error and
spin about the axis, the normalised estimation error squared (NEES) against the reported
covariance, and the Cramer-Rao bound of the same geometry (the covariance ``(J^T Sigma^-1 J)^-1``
at the truth with the true cameras and the LEDs actually seen) [1, sec. 5.2; 2, sec. 5.4].

References
----------
[1] R. Hartley and A. Zisserman, "Multiple View Geometry in Computer Vision", 2nd ed., Cambridge
    University Press, 2004.
[2] Y. Bar-Shalom, X. R. Li, T. Kirubarajan, "Estimation with Applications to Tracking and
    Navigation", Wiley, 2001 (NEES: sec. 5.4.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from cabletrack.geometry.transforms import T_from_Rt, rotation_between
from cabletrack.pose import estimate_pose
from cabletrack.pose.layout import LedLayout
from cabletrack.geometry import exp_so3
from cabletrack.pose.solve import crb_covariance, nees, pose_error
from cabletrack.pose.visibility import visible_leds
from cabletrack.sim.observations import identified_observations, simulate_observations


def grid_poses(plant, n=(5, 5, 5), *, min_elevation_deg: float | None = None) -> np.ndarray:
    """Receiver poses (k, 4, 4) on a grid of the working volume, aimed as on the focal line.

    The axis points from the grid point toward the mirror's centre of curvature C (the focal line
    through the point), or straight up where that would be lower than ``min_elevation_deg`` (default
    the plant's ``aim.min_elevation_deg``); the spin is the smallest rotation from vertical.
    """
    lo, hi = np.array(plant.workspace.min_m), np.array(plant.workspace.max_m)
    axes = [np.linspace(lo[i], hi[i], n[i]) for i in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    C = np.asarray(plant.mirror.curvature_center_m, float)
    a = C - P
    a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-9)
    el = math.radians(plant.aim.min_elevation_deg if min_elevation_deg is None else min_elevation_deg)
    a = np.where((a[:, 2] >= math.sin(el))[:, None], a, np.array([0.0, 0.0, 1.0]))
    return T_from_Rt(rotation_between(np.array([0.0, 0.0, 1.0]), a), P)


def reachable_grid_poses(plant, n=(9, 9, 9), *, wind_speed_m_s: float | None = None) -> np.ndarray:
    """The poses of ``grid_poses(plant, n)`` where the receiver can be: the working volume.

    The workspace box of the plant bounds the concept; the receiver, aimed, can be in only a part of
    it. A pose is kept when the cable robot holds it (``cdpr.wrench_feasible`` against the wind
    ``wind_speed_m_s``, default the site's design wind, from any horizontal direction: not at the
    upper exits' height, where no cable pulls up, nor far from the towers) and the receiver's axis,
    sampled from end to end, stays at least its radius above the mirror field and the ground.
    """
    from cabletrack.cdpr.workspace import wrench_feasible
    from cabletrack.optics import field_height

    T = grid_poses(plant, n)
    s = np.linspace(-0.5, 0.5, 9) * plant.receiver.length_m
    axis_points = T[:, None, :3, 3] + s[None, :, None] * T[:, None, :3, 2]
    clear = np.all(axis_points[..., 2] - field_height(plant.mirror, axis_points[..., :2])
                   >= 0.5 * plant.receiver.diameter_m, axis=1)
    T = T[clear]
    return T[wrench_feasible(plant, T, wind_speed_m_s=wind_speed_m_s).feasible]


def perturb_cameras(cameras: Sequence, rng: np.random.Generator, *, position_sigma_m: float = 0.003,
                    rotation_sigma_rad: float = 1e-4) -> list:
    """Cameras as a calibration would give them: each centre moved by N(0, position_sigma_m^2) per
    axis [m], each orientation turned about its centre by N(0, rotation_sigma_rad^2) per axis [rad]."""
    out = []
    for cam in cameras:
        T = np.asarray(cam.T_C_W, float)
        R, t = T[:3, :3], T[:3, 3]
        c = -R.T @ t + rng.normal(0.0, position_sigma_m, 3)
        R2 = exp_so3(rng.normal(0.0, rotation_sigma_rad, 3)) @ R
        out.append(cam.with_pose(T_from_Rt(R2, -R2 @ c)))
    return out


@dataclass
class AccuracyStudy:
    """Per-pose results (arrays of length k) of ``accuracy_study``."""

    T_W_R_true: np.ndarray
    valid: np.ndarray
    n_observations: np.ndarray
    position_error_m: np.ndarray
    axis_error_rad: np.ndarray
    rotation_error_rad: np.ndarray
    spin_error_rad: np.ndarray
    nees: np.ndarray
    crb_position_m: np.ndarray       # sqrt(trace) of the CRB's position block [m]
    crb_axis_rad: np.ndarray         # sqrt of the CRB's variance across the axis [rad]
    reported_position_m: np.ndarray  # sqrt(trace) of the reported covariance's position block [m]
    reason: np.ndarray

    def summary(self) -> dict:
        """p50 / p95 / max of the errors over the valid poses, NEES mean, efficiency vs the CRB."""
        v = self.valid
        def pct(x):
            x = x[v & np.isfinite(x)]
            if len(x) == 0:
                return {"p50": float("nan"), "p95": float("nan"), "max": float("nan")}
            return {"p50": float(np.percentile(x, 50)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}
        e2 = self.position_error_m[v] ** 2
        c2 = self.crb_position_m[v] ** 2
        ok = c2 > 0
        return {
            "poses": int(len(v)), "valid": int(v.sum()),
            "invalid_reasons": {r: int(np.sum(self.reason == r)) for r in np.unique(self.reason[~v])},
            "observations_per_pose_p50": float(np.median(self.n_observations)) if len(v) else float("nan"),
            "position_error_m": pct(self.position_error_m),
            "axis_error_rad": pct(self.axis_error_rad),
            "rotation_error_rad": pct(self.rotation_error_rad),
            "spin_error_rad": pct(self.spin_error_rad),
            "crb_position_m": pct(self.crb_position_m),
            "crb_axis_rad": pct(self.crb_axis_rad),
            "nees_mean": float(np.mean(self.nees[v])) if v.any() else float("nan"),
            "nees_dof": 6,
            # efficiency of the position estimate: 1 / mean over poses of (squared error / CRB trace),
            # 1 for an efficient estimator (each pose normalised, so a few poor poses do not dominate)
            "position_efficiency": float(1.0 / np.mean(e2[ok] / c2[ok])) if ok.any() and np.sum(e2) > 0 else float("nan"),
        }


def accuracy_study(cameras_true: Sequence, layout: LedLayout, T_W_R, rng: np.random.Generator, *,
                   cameras_used: Sequence | None = None, noise_px: float = 0.2, spurious: float = 0.0,
                   prior_position_m: float = 0.05, prior_rotation_rad: float = 0.01,
                   camera_pose_sigma=None, progress=None, **estimate_kwargs) -> AccuracyStudy:
    """Measure the pose at each true pose (k, 4, 4) and compare with the truth.

    Parameters
    ----------
    cameras_true : the cameras that make the observations (the truth).
    layout : LedLayout of the receiver.
    T_W_R : (k, 4, 4) true poses.
    rng : seeded numpy Generator.
    cameras_used : the cameras as the estimator knows them (default: the true ones; see
        ``perturb_cameras`` for calibration errors).
    noise_px : centroid noise per axis [px]; the estimator is told this sigma.
    prior_position_m, prior_rotation_rad : the tracking prior is the truth moved by these (per axis,
        Gaussian) [m], [rad].
    camera_pose_sigma : optional (rotation [rad], position [m]) calibration sigmas folded into the
        reported covariance (see ``solve_pose``).
    progress : optional callable(done, total) called after each pose.
    """
    T_all = np.asarray(T_W_R, float).reshape(-1, 4, 4)
    cams_est = list(cameras_true if cameras_used is None else cameras_used)
    k = len(T_all)
    out = {name: np.full(k, np.nan) for name in ("pe", "ae", "re", "se", "ne", "crb", "crba", "rep")}
    valid = np.zeros(k, bool)
    nobs = np.zeros(k, int)
    reason = np.empty(k, dtype=object)
    for i in range(k):
        T = T_all[i]
        obs = simulate_observations(cameras_true, layout, T, rng, noise_px=noise_px, spurious=spurious)
        prior = T.copy()
        prior[:3, :3] = exp_so3(rng.normal(0, prior_rotation_rad, 3)) @ T[:3, :3]
        prior[:3, 3] += rng.normal(0, prior_position_m, 3)
        res, info = estimate_pose(cams_est, None, obs, prior, layout=layout, sigma_px=noise_px,
                                  cold_start_on_failure=False, camera_pose_sigma=camera_pose_sigma,
                                  **estimate_kwargs)
        reason[i] = res.reason
        # CRB of the same geometry: the LEDs that were actually seen, the true cameras
        ci, li, _ = identified_observations(cameras_true, obs)
        nobs[i] = len(li)
        if len(li) >= 3:
            crb = crb_covariance(cameras_true, layout.positions_m, ci, li, noise_px, T)
            out["crb"][i] = math.sqrt(max(np.trace(crb[3:, 3:]), 0.0)) if np.all(np.isfinite(crb)) else np.nan
            # variance across the axis: the rotation block projected on the plane normal to the axis
            a = T[:3, 2]
            Pn = np.eye(3) - np.outer(a, a)
            out["crba"][i] = math.sqrt(max(np.trace(Pn @ crb[:3, :3] @ Pn), 0.0)) if np.all(np.isfinite(crb)) else np.nan
        if not np.all(np.isfinite(res.T_W_R)):
            continue
        valid[i] = res.valid
        e = pose_error(res.T_W_R, T)
        out["pe"][i], out["ae"][i], out["re"][i], out["se"][i] = e["position_m"], e["axis_rad"], e["rotation_rad"], e["spin_rad"]
        if np.all(np.isfinite(res.covariance)):
            out["ne"][i] = nees(e["e"], res.covariance)
            out["rep"][i] = math.sqrt(np.trace(res.covariance[3:, 3:]))
        if progress is not None:
            progress(i + 1, k)
    return AccuracyStudy(T_W_R_true=T_all, valid=valid, n_observations=nobs, position_error_m=out["pe"],
                         axis_error_rad=out["ae"], rotation_error_rad=out["re"], spin_error_rad=out["se"],
                         nees=out["ne"], crb_position_m=out["crb"], crb_axis_rad=out["crba"],
                         reported_position_m=out["rep"], reason=reason.astype(str))


def crb_study(cameras: Sequence, layout: LedLayout, T_W_R, rng: np.random.Generator, *, noise_px: float = 0.2,
              samples: int = 50) -> dict:
    """What a layout can reach at best: the Cramer-Rao bound along poses (k, 4, 4), no estimation.

    For every pose the CRB of the LEDs each camera sees is sampled (``samples`` Gaussian draws)
    and the axis tilt (the rotation's component across the axis [rad]) and position error [m] of
    the draws are pooled. Returns p95 of both, the median number of observations per pose and how
    many poses have fewer than 4. Cheap enough to compare lens, camera and LED layouts.
    """
    ax, pe, nobs, few = [], [], [], 0
    for T in np.asarray(T_W_R, float).reshape(-1, 4, 4):
        _, vis = visible_leds(cameras, layout, T)
        ci, li = np.nonzero(vis)
        nobs.append(len(ci))
        if len(ci) < 4:
            few += 1
            continue
        C = crb_covariance(cameras, layout.positions_m, ci, li, noise_px, T)
        if not np.all(np.isfinite(C)):
            few += 1
            continue
        e = rng.multivariate_normal(np.zeros(6), C, samples)
        ax.append(np.linalg.norm(np.cross(e[:, :3], T[:3, 2]), axis=1))
        pe.append(np.linalg.norm(e[:, 3:], axis=1))
    ax = np.concatenate(ax) if ax else np.array([np.nan])
    pe = np.concatenate(pe) if pe else np.array([np.nan])
    return {"axis_p95_rad": float(np.percentile(ax, 95)), "position_p95_m": float(np.percentile(pe, 95)),
            "observations_p50": float(np.median(nobs)), "poses_below_4_observations": few}

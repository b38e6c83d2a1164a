"""How the cameras' calibration errors move a measured pose: the solve's first-order sensitivity.

A camera whose true orientation or centre differs from its calibration by ``d`` (per camera: a turn
about its centre in C [rad], its centre's move in W [m]; true minus calibrated, as ``sim.twin`` draws
them) shifts every blob it sees by ``J_cam d``; the pose that fits those blobs with the calibrated
cameras then errs by ``H^-1 J^T J_cam d`` (``J`` the whitened reprojection Jacobian over the pose,
``H = J^T J``; one Gauss-Newton step from the truth, exact to first order). Over the cameras stacked,
that is the (6, 6 c) matrix of ``camera_sensitivity``: the measured pose's error (rotation vector
about the receiver's centre [rad], translation [m], left perturbation in W, docs/conventions.md) per
unit of each camera's error. Unlike pixel noise it does not average out over frames: the same errors
bias every pose by an amount that changes with where the receiver is and which cameras see it, which
is what the robot's self-calibration must know to tell the exits from the cameras (``cdpr.identify``'s
``PoseErrors``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from cabletrack.camera import cameras_from_plant

from .layout import LedLayout
from .solve import _Problem, camera_error_jacobians
from .visibility import visible_leds

__all__ = ["camera_sensitivity", "camera_pose_errors"]


def camera_sensitivity(cameras: Sequence, layout: LedLayout, T_W_R, *, sigma_px: float = 0.5) -> np.ndarray:
    """d(measured pose)/d(cameras' calibration errors) (n, 6, 6 c) at poses T_W_R (n, 4, 4) (see the
    module docstring), over the LEDs each camera sees there (``visible_leds``, the body's occlusion
    included) with an equal centroid sigma ``sigma_px`` [px] (it cancels unless the cameras differ).
    A camera that sees nothing has zero columns; a pose with fewer than 3 LEDs seen is all NaN."""
    T_all = np.asarray(T_W_R, float).reshape(-1, 4, 4)
    nc = len(cameras)
    out = np.zeros((len(T_all), 6, 6 * nc))
    for k, T in enumerate(T_all):
        _, vis = visible_leds(cameras, layout, T)
        ci, li = np.nonzero(vis)
        if len(ci) < 3:
            out[k] = np.nan
            continue
        sigma = np.full(len(ci), float(sigma_px))
        prob = _Problem(cameras, layout.positions_m, ci, li, np.zeros((len(ci), 2)), sigma)
        R, t = T[:3, :3], T[:3, 3]
        _, valid, J = prob.evaluate(R, t)
        J = np.where(valid[:, None, None], np.nan_to_num(J), 0.0)
        Jf = J.reshape(-1, 6)
        H = Jf.T @ Jf
        try:
            Hinv = np.linalg.inv(H)
        except np.linalg.LinAlgError:
            out[k] = np.nan
            continue
        for c, idx, Jc in camera_error_jacobians(cameras, layout.positions_m[li] @ R.T + t, ci, sigma):
            Jc = np.where(valid[idx, None, None], Jc, 0.0)
            out[k, :, 6 * c:6 * c + 6] = Hinv @ (J[idx].reshape(-1, 6).T @ Jc.reshape(-1, 6))
    return out


def camera_pose_errors(plant, T_W_R, *, rotation_rad: float = 1e-4, position_m: float = 3e-3,
                       sigma_px: float = 0.5, cameras: Sequence | None = None):
    """The cameras' calibration errors as the pose error model of ``cdpr.identify`` (``PoseErrors``) at
    the measured poses T_W_R (n, 4, 4): six parameters per camera under a prior of ``rotation_rad``
    per axis (about its centre) and ``position_m`` per axis (its centre), the camera network's
    calibration uncertainty (the twin's defaults: 0.1 mrad, 3 mm). cameras: the CameraModels the
    poses were measured with (default the plant's)."""
    from cabletrack.cdpr.identify import PoseErrors

    cams = cameras_from_plant(plant) if cameras is None else list(cameras)
    S = camera_sensitivity(cams, LedLayout.from_plant(plant), T_W_R, sigma_px=sigma_px)
    return PoseErrors.cameras([c.name for c in cams], S, rotation_rad=rotation_rad, position_m=position_m)

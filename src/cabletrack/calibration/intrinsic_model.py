"""Intrinsic parameter vectors of the calibration models and what they imply: Jacobians, covariance.

``PARAMETER_NAMES[model]`` orders each calibration model's parameters (``pinhole``: 5 distortion
coefficients, ``pinhole8``: OpenCV's rational model, ``fisheye``: Kannala-Brandt, ``omnidir``:
Scaramuzza with zero skew); the projection and its d(uv)/d(intrinsics) are the one camera model's
(``cabletrack.camera.models``). Covariances are ``s^2 (J^T J)^-1`` marginalised onto the
intrinsics by the Schur complement over the per-view board poses (detection noise only,
independent and identical, not model error).
"""

from __future__ import annotations

import numpy as np

from cabletrack.calibration.board import Board
from cabletrack.calibration.errors import CalibrationError
from cabletrack.camera import CameraModel
from cabletrack.geometry import skew

CALIBRATION_MODELS = ("pinhole", "pinhole8", "fisheye", "omnidir")
PARAMETER_NAMES = {
    "pinhole": ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"],
    "pinhole8": ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
    "fisheye": ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"],
    "omnidir": ["fx", "fy", "cx", "cy", "b2", "b3", "b4"],
}


def camera_from_parameters(model: str, params, width: int, height: int, name: str = "camera") -> CameraModel:
    """A CameraModel from a parameter vector in ``PARAMETER_NAMES[model]`` order."""
    p = np.asarray(params, dtype=float)
    K = np.array([[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]])
    cam_model = "pinhole" if model.startswith("pinhole") else model
    return CameraModel(name, cam_model, width, height, K, p[4:])


def parameters_from_camera(model: str, cam: CameraModel) -> np.ndarray:
    K = cam.K
    d = np.zeros(len(PARAMETER_NAMES[model]) - 4)
    n = min(d.size, cam.dist.size)
    d[:n] = cam.dist[:n]
    return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d])


def project_with_intrinsic_jacobian(cam: CameraModel, model: str, p_C: np.ndarray):
    """uv (n, 2), valid (n,), J_point (n, 2, 3), J_intr (n, 2, P) for the calibration parameters.

    The camera model's own derivatives (``CameraModel.project_camera(..., intrinsic_jacobian=True)``)
    taken at the columns of ``PARAMETER_NAMES[model]`` (zero skew).
    """
    names = cam.intrinsic_names
    if any(nm not in names for nm in PARAMETER_NAMES[model]):  # fewer coefficients than the parameter set
        cam = camera_from_parameters(model, parameters_from_camera(model, cam), cam.width, cam.height, cam.name)
        names = cam.intrinsic_names
    uv, valid, Jp, Jt = cam.project_camera(p_C, jacobian=True, intrinsic_jacobian=True)
    return uv, valid, Jp, Jt[:, :, [names.index(nm) for nm in PARAMETER_NAMES[model]]]


def _residuals_and_jacobian(cam, model, obj, obs, T_C_B):
    """Stacked residuals (V, n, 2), valid (V, n), J_intr (V, n, 2, P), J_pose (V, n, 2, 6) (left perturbation)."""
    V, n = obs.shape[:2]
    p_C = np.einsum("vij,nj->vni", T_C_B[:, :3, :3], obj) + T_C_B[:, None, :3, 3]
    uv, valid, Jp, Ji = project_with_intrinsic_jacobian(cam, model, p_C.reshape(-1, 3))
    Jp = Jp.reshape(V, n, 2, 3)
    Rp = p_C - T_C_B[:, None, :3, 3]
    Jpose = np.concatenate([-(Jp @ skew(Rp)), Jp], axis=-1)
    return (uv.reshape(V, n, 2) - obs), valid.reshape(V, n), Ji.reshape(V, n, 2, -1), Jpose


def intrinsic_covariance(cam: CameraModel, model: str, board: Board, obs: np.ndarray, T_C_B: np.ndarray):
    """Covariance of the intrinsics (P, P) and the residual scale s^2 [px^2].

    obs : (V, n, 2) detections; T_C_B : (V, 4, 4) poses at the solution. The poses are
    marginalised out (Schur complement); s^2 = sum r^2 / (2 N - P - 6 V).
    """
    r, valid, Ji, Jx = _residuals_and_jacobian(cam, model, board.object_points(), obs, T_C_B)
    if not valid.all():
        raise CalibrationError(f"{int((~valid).sum())} detected points fall outside the model's valid field")
    V, n = obs.shape[:2]
    P = Ji.shape[-1]
    Ji = Ji.reshape(V, 2 * n, P)
    Jx = Jx.reshape(V, 2 * n, 6)
    dof = 2 * V * n - P - 6 * V
    if dof <= 0:
        raise CalibrationError(f"too few observations for {P} intrinsics and {V} poses")
    s2 = float(np.sum(r ** 2) / dof)
    H = np.einsum("vmi,vmj->ij", Ji, Ji)
    for v in range(V):
        Hxx = Jx[v].T @ Jx[v]
        Hix = Ji[v].T @ Jx[v]
        H -= Hix @ np.linalg.solve(Hxx, Hix.T)
    return s2 * np.linalg.inv(H), s2


def projection_std(cam: CameraModel, model: str, covariance: np.ndarray, rays_C) -> np.ndarray:
    """Standard deviation of the projection of fixed camera-frame rays (..., 3), from the intrinsics'
    covariance: sqrt(trace(J C J^T)) per ray, the radius of the 1-sigma error (x and y together). [px]"""
    rays = np.asarray(rays_C, dtype=float)
    shape = rays.shape[:-1]
    _, valid, _, J = project_with_intrinsic_jacobian(cam, model, rays.reshape(-1, 3))
    var = np.einsum("nip,pq,niq->n", J, covariance, J)
    return np.where(valid, np.sqrt(np.maximum(var, 0.0)), np.nan).reshape(shape)



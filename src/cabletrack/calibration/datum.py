"""Datum of a self-calibrated camera network: the similarity that takes it to the world frame.

A bundle adjustment without control points gives the cameras in the frame of a reference
camera with an arbitrary scale (7 free degrees of freedom). Two ways to fix them:

- **Reference targets** measured in W by an external system (total station, laser tracker) and
  seen by the cameras: the similarity ``X_W = s R X_N + t`` from the network frame N to W is the
  least-squares fit of Umeyama ("Least-squares estimation of transformation parameters between
  two point patterns", IEEE TPAMI 13(4), 1991, Eqs. 40-42), with its covariance by linear
  propagation of the targets' covariances in both frames.
- **A wand of known length and the ground**: the scale from the mean distance between the
  wand's two LEDs, the z axis from a plane fitted to points on the ground (origin at their
  centroid, x toward a chosen point).

The cameras' world poses and their standard deviations are propagated through the whole chain
(network parameters and targets -> fitted similarity -> world poses), so the result does not
depend on the gauge the bundle adjustment used: a camera held fixed there gets its uncertainty
from the datum here.

Pose covariances are 6x6 over (rotation vector, translation) of ``T_C_W`` with the rotation
perturbation on the left (docs/conventions.md). Camera centres are ``c_W = -R_C_W^T t_C_W``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cabletrack.geometry.alignment import umeyama  # noqa: F401 (importable from here too)
from cabletrack.geometry.transforms import R_from_rvec, rvec_from_R

__all__ = ["Similarity", "umeyama", "fit_similarity", "NetworkInWorld", "network_to_world",
           "similarity_from_wand_and_ground", "apply_similarity_to_poses"]


@dataclass
class Similarity:
    """``X_W = s R X_N + t``. cov: 7x7 over (rotation vector (left), translation [m], log scale)."""

    s: float
    R: np.ndarray
    t: np.ndarray
    cov: np.ndarray | None = None
    rms_m: float = float("nan")
    residuals_m: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def apply(self, X) -> np.ndarray:
        """Map points (..., 3) from the network frame to W [m]."""
        return self.s * np.einsum("ij,...j->...i", self.R, np.asarray(X, float)) + self.t


def _sim_params(s, R, t, R0) -> np.ndarray:
    return np.concatenate([rvec_from_R(R @ R0.T), t, [np.log(s)]])


def fit_similarity(src, dst, *, cov_src=None, sigma_dst_m=None, with_scale: bool = True) -> Similarity:
    """Umeyama fit with its covariance.

    Parameters
    ----------
    src : (n, 3) points in the network frame; dst : (n, 3) the same points in W [m].
    cov_src : (3n, 3n) covariance of src (e.g. from the bundle adjustment), or None (exact).
    sigma_dst_m : (n,) or scalar survey standard deviation per axis [m], or None (exact).

    The covariance of (rotation vector, translation, log s) is J Sigma J^T with J the Jacobian of
    the closed-form fit with respect to all inputs, by central differences.
    """
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    s, R, t = umeyama(src, dst, with_scale=with_scale)
    res = dst - (s * src @ R.T + t)
    n = len(src)
    cov = None
    if cov_src is not None or sigma_dst_m is not None:
        Sin = np.zeros((6 * n, 6 * n))
        if cov_src is not None:
            Sin[:3 * n, :3 * n] = np.asarray(cov_src, float)
        if sigma_dst_m is not None:
            sd = np.broadcast_to(np.asarray(sigma_dst_m, float), (n,))
            Sin[3 * n:, 3 * n:] = np.diag(np.repeat(sd**2, 3))
        z0 = np.concatenate([src.ravel(), dst.ravel()])
        scale = max(float(np.ptp(dst)), float(np.ptp(src)), 1e-9)
        h = 1e-6 * scale

        def g(z):
            a, b = z[:3 * n].reshape(n, 3), z[3 * n:].reshape(n, 3)
            return _sim_params(*umeyama(a, b, with_scale=with_scale), R)

        J = np.zeros((7, 6 * n))
        for i in range(6 * n):
            if Sin[i, i] == 0:
                continue
            zp, zm = z0.copy(), z0.copy()
            zp[i] += h
            zm[i] -= h
            J[:, i] = (g(zp) - g(zm)) / (2 * h)
        cov = J @ Sin @ J.T
    return Similarity(s, R, t, cov, float(np.sqrt(np.mean(np.sum(res**2, axis=1)))), res,
                      {"n_targets": n, "method": "umeyama-1991"})


def apply_similarity_to_poses(sim: Similarity, rvec, tvec) -> tuple[np.ndarray, np.ndarray]:
    """World poses (rvec, tvec) (n, 3) of cameras given in the network frame: T_C_W = T_C_N S^-1.

    With ``X_W = s R X_N + t`` and ``X_C = s (R_C_N X_N + t_C_N)`` (metric camera frame):
    ``R_C_W = R_C_N R^T`` and ``t_C_W = s t_C_N - R_C_W t``.
    """
    R_CN = R_from_rvec(np.asarray(rvec, float))
    R_CW = R_CN @ sim.R.T
    t_CW = sim.s * np.asarray(tvec, float) - np.einsum("nij,j->ni", R_CW, sim.t)
    return rvec_from_R(R_CW), t_CW


@dataclass
class NetworkInWorld:
    """Cameras in W. rvec, tvec (n_cam, 3) T_C_W; centre_m (n_cam, 3); cov_pose (n_cam, 6, 6) over
    (rotation vector (left), translation) of T_C_W; centre_std_m (n_cam, 3); rotation_std_rad
    (n_cam, 3); similarity; target_residuals_m (n_t, 3)."""

    rvec: np.ndarray
    tvec: np.ndarray
    centre_m: np.ndarray
    cov_pose: np.ndarray
    cov_centre: np.ndarray
    centre_std_m: np.ndarray
    rotation_std_rad: np.ndarray
    similarity: Similarity
    info: dict = field(default_factory=dict)


def network_to_world(rvec_N, tvec_N, targets_N, targets_W, *, cov_joint=None, sigma_W_m=0.001,
                     with_scale: bool = True) -> NetworkInWorld:
    """Move a network to W with reference targets and propagate every uncertainty.

    Parameters
    ----------
    rvec_N, tvec_N : (n_cam, 3) camera poses T_C_N in the network frame N [rad], [N units].
    targets_N : (n_t, 3) the targets as the bundle adjustment found them in N.
    targets_W : (n_t, 3) their surveyed positions in W [m].
    cov_joint : (6 n_cam + 3 n_t) square covariance of (rvec_0, tvec_0, ..., targets_N) from the
        bundle adjustment (in its gauge), or None to ignore the network's own uncertainty.
    sigma_W_m : survey standard deviation per axis [m] (scalar or (n_t,)).

    Returns
    -------
    NetworkInWorld: poses, centres and their covariances in W.
    """
    rvec_N = np.asarray(rvec_N, float)
    tvec_N = np.asarray(tvec_N, float)
    XN = np.asarray(targets_N, float)
    XW = np.asarray(targets_W, float)
    n_cam, n_t = len(rvec_N), len(XN)
    if XW.shape != XN.shape or n_t < 3:
        raise ValueError(f"targets_N and targets_W must both be (n >= 3, 3), got {XN.shape} and {XW.shape}")
    nz = 6 * n_cam + 3 * n_t
    sd = np.broadcast_to(np.asarray(sigma_W_m, float), (n_t,))
    cov_in = np.zeros((nz + 3 * n_t, nz + 3 * n_t))
    if cov_joint is not None:
        cov_joint = np.asarray(cov_joint, float)
        if cov_joint.shape != (nz, nz):
            raise ValueError(f"cov_joint must be ({nz}, {nz}) for {n_cam} cameras and {n_t} targets, got {cov_joint.shape}")
        cov_in[:nz, :nz] = cov_joint
    cov_in[nz:, nz:] = np.diag(np.repeat(sd**2, 3))
    cov_src = cov_joint[6 * n_cam:, 6 * n_cam:] if cov_joint is not None else None
    sim = fit_similarity(XN, XW, cov_src=cov_src, sigma_dst_m=sd, with_scale=with_scale)
    rv_W, tv_W = apply_similarity_to_poses(sim, rvec_N, tvec_N)
    R_W = R_from_rvec(rv_W)

    def chain(z):
        rv = z[:6 * n_cam].reshape(n_cam, 6)
        xn = z[6 * n_cam:nz].reshape(n_t, 3)
        xw = z[nz:].reshape(n_t, 3)
        s, R, t = umeyama(xn, xw, with_scale=with_scale)
        rr, tt = apply_similarity_to_poses(Similarity(s, R, t), rv[:, :3], rv[:, 3:])
        Rr = R_from_rvec(rr)
        dr = rvec_from_R(Rr @ np.swapaxes(R_W, 1, 2))  # left perturbation w.r.t. the estimate
        centre = -np.einsum("nji,nj->ni", Rr, tt)
        return np.concatenate([dr, tt, centre], axis=1).ravel()

    z0 = np.concatenate([np.concatenate([rvec_N, tvec_N], axis=1).ravel(), XN.ravel(), XW.ravel()])
    J = np.zeros((9 * n_cam, len(z0)))
    span = max(float(np.ptp(XN)), 1e-9)
    for i in range(len(z0)):
        if cov_in[i, i] == 0:
            continue
        h = 1e-6 * (span if i >= 6 * n_cam else 1.0) if i < nz else 1e-6 * max(float(np.ptp(XW)), 1e-9)
        zp, zm = z0.copy(), z0.copy()
        zp[i] += h
        zm[i] -= h
        J[:, i] = (chain(zp) - chain(zm)) / (2 * h)
    C = J @ cov_in @ J.T
    cov_pose = np.zeros((n_cam, 6, 6))
    cov_centre = np.zeros((n_cam, 3, 3))
    for c in range(n_cam):
        b = slice(9 * c, 9 * c + 6)
        cov_pose[c] = C[b, b]
        bc = slice(9 * c + 6, 9 * c + 9)
        cov_centre[c] = C[bc, bc]
    centre = -np.einsum("nji,nj->ni", R_W, tv_W)
    return NetworkInWorld(rv_W, tv_W, centre, cov_pose, cov_centre,
                          np.sqrt(np.einsum("nii->ni", cov_centre)), np.sqrt(np.einsum("nii->ni", cov_pose[:, :3, :3])),
                          sim, {"targets": n_t, "target_rms_m": sim.rms_m,
                                "cov_pose_joint": C[np.concatenate([np.arange(9 * c, 9 * c + 6) for c in range(n_cam)])][
                                    :, np.concatenate([np.arange(9 * c, 9 * c + 6) for c in range(n_cam)])]})


def similarity_from_wand_and_ground(X_N, wand_pairs, wand_length_m, ground_idx, *, x_toward_idx=None,
                                    up_hint_N=None) -> Similarity:
    """Similarity to a world frame from a wand of known length and points on the ground.

    Parameters
    ----------
    X_N : (n, 3) points in the network frame.
    wand_pairs : (m, 2) indices of the wand's two LEDs in the same frame.
    wand_length_m : distance between them [m].
    ground_idx : indices of (>= 3) points lying on the ground plane z = 0.
    x_toward_idx : index of a ground point that defines +x (default: the first ground point).
    up_hint_N : (3,) a direction in N that points up (e.g. toward the cameras); the plane's normal
        is flipped to agree with it.

    Returns a Similarity (no covariance) with origin at the ground points' centroid.
    """
    X = np.asarray(X_N, float)
    pairs = np.asarray(wand_pairs, int).reshape(-1, 2)
    if len(pairs) < 1 or wand_length_m <= 0:
        raise ValueError(f"need >= 1 wand pair and a positive length, got {len(pairs)} pairs, {wand_length_m} m")
    d = np.linalg.norm(X[pairs[:, 0]] - X[pairs[:, 1]], axis=1)
    s = float(wand_length_m / np.mean(d))
    G = X[np.asarray(ground_idx, int)]
    if len(G) < 3:
        raise ValueError(f"need >= 3 ground points, got {len(G)}")
    g0 = G.mean(0)
    _, _, Vt = np.linalg.svd(G - g0)
    nrm = Vt[2]
    if up_hint_N is not None and np.dot(nrm, up_hint_N) < 0:
        nrm = -nrm
    xt = X[int(x_toward_idx)] if x_toward_idx is not None else G[0]
    ex = (xt - g0) - np.dot(xt - g0, nrm) * nrm
    ex /= np.linalg.norm(ex)
    ey = np.cross(nrm, ex)
    R = np.vstack([ex, ey, nrm])  # rows: world axes in N -> maps N to W
    t = -s * R @ g0
    return Similarity(s, R, t, None, float("nan"), None,
                      {"method": "wand-and-ground", "wand_length_std_rel": float(np.std(d) / np.mean(d))})

"""Bundle adjustment of a camera network: camera poses, 3-D points and optionally intrinsics.

Minimises the robust sum of squared, sigma-whitened reprojection errors

    sum_k rho( || (pi(q_c, T_C_W,c, X_p) - uv_k) / sigma_k ||^2 )

over every camera pose ``T_C_W`` (rotation vector, translation), every structure (a point
``X_p``, or a rigid body of known layout: one pose per frame of the receiver) and, where asked,
each camera's focal length, principal point and distortion.

Solver (measured in bench/bench_bundle.py, chosen): Levenberg-Marquardt on the reduced camera
system (Schur complement over the structure blocks), robust loss by IRLS. scipy's
``least_squares`` is kept as an option and baseline (analytic sparse Jacobian, finite differences
over ``jac_sparsity``, or dense): its trust-region reflective method with LSMR stalls on these
ill-conditioned problems. The projection is cabletrack.camera's (``project_intrinsics``: pinhole,
fisheye and omnidir, with the analytic Jacobians over the point, the pose and the intrinsics); a
rotation derivative uses the left Jacobian of SO(3): ``d(R(r) v)/dr = -[R v]x J_l(r)``.

Intrinsics: each camera has its model's intrinsic vector (``cabletrack.camera.intrinsic_names``)
and a choice of which of them are refined: names from that list, and ``f`` for the focal length
at a fixed aspect ``fy / fx``. The default parametrisation of a pinhole network (``q``:
``INTRINSIC_NAMES`` = f cx cy k1 k2 p1 p2 k3, with ``aspect``) is one such choice.

Gauge: a self-calibration has no world frame and no scale (7 degrees of freedom). They are fixed
cleanly by holding the reference camera's pose and one translation component (the largest) of
a second camera constant; nothing else is constrained. The covariance of the camera parameters
(and of any points asked for) is the inverse of the reduced (Schur complement) normal matrix in
that gauge, scaled by the a-posteriori variance factor chi^2 / dof.

References: Triggs, McLauchlan, Hartley, Fitzgibbon, "Bundle adjustment - a modern synthesis",
Vision Algorithms: Theory and Practice, LNCS 1883, 2000 (gauge, Schur complement, covariance);
Hartley and Zisserman, Multiple View Geometry, 2nd ed., 2003, App. 6.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from cabletrack.camera.models import intrinsic_names, project_intrinsics
from cabletrack.geometry.robust import robust_loss as _robust
from cabletrack.geometry.so3 import left_jacobian_so3
from cabletrack.geometry.transforms import R_from_rvec, skew

log = logging.getLogger(__name__)

INTRINSIC_NAMES = ("f", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
__all__ = ["BundleProblem", "BundleResult", "BundleInfo", "NetworkIntrinsics", "bundle_adjust", "INTRINSIC_NAMES",
           "intrinsics_from_K"]


def intrinsics_from_K(K, dist=None) -> tuple[np.ndarray, float]:
    """Intrinsic vector ``(f, cx, cy, k1, k2, p1, p2, k3)`` and aspect ``fy / fx`` from K (3, 3) and dist."""
    K = np.asarray(K, dtype=float)
    d = np.zeros(5)
    if dist is not None:
        dd = np.asarray(dist, dtype=float).ravel()[:5]
        d[: len(dd)] = dd
    q = np.array([K[0, 0], K[0, 2], K[1, 2], d[0], d[1], d[2], d[3], d[4]])
    return q, float(K[1, 1] / K[0, 0])


@dataclass
class NetworkIntrinsics:
    """The intrinsics of a network's cameras, in the form the one projection core takes.

    models : (n_cam,) model names; theta : (n_cam, m) intrinsic vectors (each camera's
    ``intrinsic_names``, zero-padded to the longest); n_theta : (n_cam,) their lengths;
    limit : (n_cam,) the field limit each model needs (omnidir: rho_max), NaN for none (the
    bundle does not mask: a pinhole or fisheye point off the field keeps its formula's pixel).
    """

    models: tuple
    theta: np.ndarray
    n_theta: np.ndarray
    limit: np.ndarray

    @classmethod
    def from_q(cls, q, aspect) -> "NetworkIntrinsics":
        """Pinhole cameras from the default vectors q (n_cam, 8) (``INTRINSIC_NAMES``) and aspects (n_cam,)."""
        q = np.asarray(q, float).reshape(-1, 8)
        a = np.asarray(aspect, float).reshape(-1)
        th = np.column_stack([q[:, 0], q[:, 0] * a, q[:, 1], q[:, 2], np.zeros(len(q)), q[:, 3:8]])
        return cls(("pinhole",) * len(q), th, np.full(len(q), 10), np.full(len(q), np.nan))

    @classmethod
    def from_cameras(cls, cameras) -> "NetworkIntrinsics":
        """From ``CameraModel`` objects (their poses are not used)."""
        n = np.array([c.intrinsics.size for c in cameras], int)
        th = np.zeros((len(cameras), int(n.max())))
        for i, c in enumerate(cameras):
            th[i, : n[i]] = c.intrinsics
        lim = np.array([c.field_limit if c.model == "omnidir" else np.nan for c in cameras], float)
        return cls(tuple(c.model for c in cameras), th, n, lim)

    def q(self) -> np.ndarray:
        """(n_cam, 8) the default vectors f cx cy k1 k2 p1 p2 k3 (pinhole; NaN rows for other models)."""
        q = np.full((len(self.models), 8), np.nan)
        for c, m in enumerate(self.models):
            if m == "pinhole":
                t = self.theta[c]
                q[c, :3] = t[[0, 2, 3]]
                q[c, 3:] = 0.0
                nd = min(int(self.n_theta[c]) - 5, 5)
                q[c, 3:3 + nd] = t[5:5 + nd]
        return q

    def rows(self, cam):
        """[(model, observation rows)] of observations made by cameras ``cam`` (n_obs,)."""
        ms = np.array(self.models)[cam]
        present = sorted(set(self.models))
        if len(present) == 1:
            return [(present[0], slice(None))]
        return [(m, np.flatnonzero(ms == m)) for m in present]

    def project(self, theta, cam, R, t, X, jacobian: bool = False, intrinsic_jacobian: bool = False, groups=None):
        """Pixels (n, 2) [px] and depth z (n,) [m] of points X (n, 3) in W through cameras ``cam`` (n,)
        with T_C_W (R (n, 3, 3), t (n, 3)) and intrinsics ``theta`` (n_cam, m); with ``jacobian``
        also d(uv)/d(p_C) (n, 2, 3) and (when asked) d(uv)/d(theta) (n, 2, m)."""
        Xc = np.einsum("...ij,...j->...i", R, X) + t
        n = len(Xc)
        uv = np.empty((n, 2))
        J_C = np.empty((n, 2, 3)) if jacobian else None
        J_t = np.zeros((n, 2, theta.shape[1])) if jacobian and intrinsic_jacobian else None
        for model, rows in (groups if groups is not None else self.rows(cam)):
            c = cam[rows]
            lim = self.limit[c] if model == "omnidir" else None
            nt = int(self.n_theta[c].max()) if np.size(c) else 0
            out = project_intrinsics(model, theta[c, :nt], Xc[rows], limit=lim, jacobian=jacobian,
                                     intrinsic_jacobian=intrinsic_jacobian)
            uv[rows] = out[0]
            if jacobian:
                J_C[rows] = out[2]
                if intrinsic_jacobian:
                    J_t[rows, :, :nt] = out[3]
        if not jacobian:
            return uv, Xc[:, 2]
        return uv, Xc[:, 2], J_C, J_t


@dataclass
class BundleProblem:
    """Everything a bundle adjustment needs; arrays are modified only by copy.

    cam, point : (n_obs,) int indices; uv (n_obs, 2) [px]; sigma_px (n_obs,) [px].
    rvec, tvec : (n_cam, 3) initial T_C_W [rad], [m]; X : (n_points, 3) initial points.
    q : (n_cam, 8) intrinsics (INTRINSIC_NAMES) of pinhole cameras; aspect : (n_cam,) fy / fx;
        both None when ``cameras`` are given.
    free_intrinsics : intrinsics to estimate (others held): one tuple for every camera, or one
        tuple per camera; names from INTRINSIC_NAMES (with ``q``) or from each camera's
        ``intrinsic_names`` and ``f`` (fx and fy at a fixed aspect) (with ``cameras``).
    cameras : (n_cam,) ``CameraModel`` whose models and intrinsics are used (any model; their
        poses are ignored: rvec, tvec are), or None (pinhole cameras from q and aspect).
    fixed_cameras : camera indices whose pose is held entirely.
    scale_camera : (camera index, translation component) held to fix the scale, or None.
    fixed_points : (n_points,) bool, points held (e.g. surveyed targets), or None.
    body : (n_points,) bool, structures that are rigid bodies of known layout (the receiver in
        one frame) rather than points, or None (all points). A body's pose is ``X`` (its
        translation t_W_B [m]) and ``body_rvec`` (n_points, 3) (rotation vector of R_W_B [rad]);
        an observation of a body sees the body point ``local`` (n_obs, 3) [m], in W at
        ``R_W_B local + t_W_B``. Bodies make the scale known: then give no scale_camera.
    """

    cam: np.ndarray
    point: np.ndarray
    uv: np.ndarray
    sigma_px: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    X: np.ndarray
    q: np.ndarray
    aspect: np.ndarray
    free_intrinsics: tuple = ()
    fixed_cameras: tuple = (0,)
    scale_camera: tuple | None = None
    fixed_points: np.ndarray | None = None
    body: np.ndarray | None = None
    body_rvec: np.ndarray | None = None
    local: np.ndarray | None = None
    cameras: list | None = None

    def __post_init__(self) -> None:
        n_cam = len(self.rvec)
        per = self.free_per_camera()
        if len(per) != n_cam:
            raise ValueError(f"free_intrinsics has {len(per)} entries for {n_cam} cameras")
        for c, names in enumerate(per):
            ok = self.accepted_names(c)
            bad = [n for n in names if n not in ok]
            if bad:
                raise ValueError(f"free_intrinsics {bad} of camera {c} not in {ok}")

    def free_per_camera(self) -> list:
        """The free intrinsics of each camera, a list of n_cam tuples."""
        f = self.free_intrinsics
        if len(f) and not isinstance(f[0], str):
            return [tuple(x) for x in f]
        return [tuple(f)] * len(self.rvec)

    def accepted_names(self, c: int) -> tuple:
        if self.cameras is None:
            return INTRINSIC_NAMES
        cam = self.cameras[c]
        return ("f",) + intrinsic_names(cam.model, cam.dist.size)

    def intrinsics(self) -> NetworkIntrinsics:
        if self.cameras is not None:
            return NetworkIntrinsics.from_cameras(self.cameras)
        return NetworkIntrinsics.from_q(self.q, self.aspect)


@dataclass
class BundleResult:
    """Result of :func:`bundle_adjust`.

    rvec, tvec (n_cam, 3); X (n_points, 3); q (n_cam, 8) intrinsics (INTRINSIC_NAMES; NaN rows
    for cameras that are not pinhole); intrinsics (n_cam, m) every camera's intrinsic vector;
    cameras: the refined ``CameraModel`` (with their poses) when the problem had cameras, else
    None; residual_px (n_obs, 2)
    reprojection errors (projected - observed) [px]; cov_cameras: (n_cam, 6 + n_free, 6 + n_free) marginal
    covariances over (rotation vector, translation, free intrinsics) in the gauge used (zeros for
    held parameters), or None; cov_joint: the full covariance over the camera parameters and the
    points asked for (see ``param_index``), or None.
    """

    rvec: np.ndarray
    tvec: np.ndarray
    X: np.ndarray
    q: np.ndarray
    aspect: np.ndarray
    residual_px: np.ndarray
    cov_cameras: np.ndarray | None = None
    cov_joint: np.ndarray | None = None
    param_index: dict = field(default_factory=dict)
    body_rvec: np.ndarray | None = None
    intrinsics: np.ndarray | None = None
    cameras: list | None = None

    @property
    def error_px(self) -> np.ndarray:
        """(n_obs,) reprojection error norms [px]."""
        return np.linalg.norm(self.residual_px, axis=-1)


@dataclass
class BundleInfo:
    """How a bundle adjustment went (the second of ``bundle_adjust``'s ``(result, info)``).

    iterations; cost: final robust cost (half the sum of rho); stop: why it stopped; time_s [s];
    success; status (0 iteration limit, 1 converged, 2 no further decrease; scipy's for scipy);
    function_evaluations; solver; loss; n_params, n_residuals, chi2 (sum of squared whitened
    residuals), dof, variance_factor (chi2 / dof, scales the covariance); behind_camera (number
    of observations whose point is behind its camera); final_lambda (schur-lm's damping).
    """

    iterations: int
    cost: float
    stop: str
    time_s: float
    success: bool
    status: int = 0
    function_evaluations: int = 0
    solver: str = ""
    loss: str = ""
    n_params: int = 0
    n_residuals: int = 0
    chi2: float = float("nan")
    dof: int = 0
    variance_factor: float = float("nan")
    behind_camera: int = 0
    final_lambda: float = float("nan")


class _Problem:
    """Index bookkeeping shared by the solvers: held parameters, per-camera groups, covisibility.

    The structure (points and rigid bodies) lives in Z (n_struct, b): b = 3 (positions) when all
    structures are points, b = 6 (translation, rotation vector) when any is a rigid body; a
    point's rotation part is held at zero.
    """

    def __init__(self, prob: BundleProblem):
        self.p = prob
        self.cam = np.asarray(prob.cam, int)
        self.pt = np.asarray(prob.point, int)
        self.n_cam = len(prob.rvec)
        self.n_pt = len(prob.X)
        self.intr = prob.intrinsics()
        self._setup_intrinsics(prob)
        held = np.zeros((self.n_cam, self.npc), bool)
        held[:, 6:] = self.pad_q
        for c in prob.fixed_cameras:
            held[c, :6] = True
        if prob.scale_camera is not None:
            held[prob.scale_camera[0], 3 + prob.scale_camera[1]] = True
        self.held_c = held
        self.body = np.zeros(self.n_pt, bool) if prob.body is None else np.asarray(prob.body, bool)
        self.b = 6 if self.body.any() else 3
        if self.body.any():
            if prob.local is None or np.shape(prob.local) != (len(self.cam), 3):
                raise ValueError("rigid bodies need local (n_obs, 3) body coordinates of every observation")
            self.local = np.asarray(prob.local, float)
            self.obs_body = self.body[self.pt]
        hp = np.zeros((self.n_pt, self.b), bool)
        if prob.fixed_points is not None:
            hp[np.asarray(prob.fixed_points, bool)] = True
        if self.b == 6:
            hp[~self.body, 3:] = True
        self.held_p = hp
        self.by_cam = [np.flatnonzero(self.cam == c) for c in range(self.n_cam)]
        # groups: the observations of one structure by one camera (a body's LEDs, repeated sightings)
        key = self.pt * self.n_cam + self.cam
        self.order = np.argsort(key, kind="stable")
        uk, starts = np.unique(key[self.order], return_index=True)
        self.starts = starts
        self.trivial_groups = len(uk) == len(key)
        self.g_struct = uk // self.n_cam
        self.g_cam = uk % self.n_cam
        Ag = np.full((self.n_pt, self.n_cam), -1, dtype=int)
        Ag[self.g_struct, self.g_cam] = np.arange(len(uk))
        self.Ag = Ag
        # camera pairs that share a structure: (ci, cj, group indices)
        self.pairs = []
        for ci in range(self.n_cam):
            for cj in range(ci, self.n_cam):
                both = np.flatnonzero((Ag[:, ci] >= 0) & (Ag[:, cj] >= 0))
                if len(both):
                    self.pairs.append((ci, cj, Ag[both, ci], Ag[both, cj]))
        self.w = 1.0 / np.asarray(prob.sigma_px, float)
        self.groups = self.intr.rows(self.cam)

    def _setup_intrinsics(self, prob: BundleProblem) -> None:
        """Map of each camera's free intrinsics dq (n_cam, nq) onto its intrinsic vector: M (n_cam, m, nq)."""
        per = prob.free_per_camera()
        legacy = {"f": 0, "cx": 2, "cy": 3, "k1": 5, "k2": 6, "p1": 7, "p2": 8, "k3": 9}
        nq = max((len(p) for p in per), default=0)
        th = self.intr.theta
        self.aspect = np.asarray(prob.aspect, float) if prob.cameras is None else th[:, 1] / th[:, 0]
        self.M = np.zeros((self.n_cam, th.shape[1], nq))
        self.tie = np.zeros(self.n_cam, bool)
        self.pad_q = np.ones((self.n_cam, nq), bool)
        self.qcol = np.zeros((self.n_cam, nq), int)  # the intrinsic each free parameter is (f: fx)
        for c, names in enumerate(per):
            idx = legacy if prob.cameras is None else {n: i for i, n in enumerate(prob.accepted_names(c)[1:])} | {"f": 0}
            for j, nm in enumerate(names):
                self.M[c, idx[nm], j] = 1.0
                self.qcol[c, j] = idx[nm]
                if nm == "f":
                    self.M[c, 1, j] = self.aspect[c]
                    self.tie[c] = True
                self.pad_q[c, j] = False
        self.nq = nq
        self.npc = 6 + nq

    def update_intrinsics(self, theta, dq):
        """Intrinsic vectors after the step dq (n_cam, nq) (fy kept at its aspect where f is free)."""
        if self.nq == 0:
            return theta
        t = theta + np.einsum("cmj,cj->cm", self.M, dq)
        t[self.tie, 1] = self.aspect[self.tie] * t[self.tie, 0]
        return t

    def world_points(self, Z, jac: bool):
        """World points (n_obs, 3) of every observation and d(X_W)/d(structure) (n_obs, 3, b)."""
        X = Z[self.pt, :3]
        if self.b == 3:
            return X, None
        Rb = R_from_rvec(Z[:, 3:])
        RL = np.einsum("kij,kj->ki", Rb[self.pt], self.local)
        RL[~self.obs_body] = 0.0
        Xw = X + RL
        if not jac:
            return Xw, None
        D = np.zeros((len(self.pt), 3, 6))
        D[:, :, :3] = np.eye(3)
        Jl = left_jacobian_so3(Z[:, 3:])[self.pt]
        D[:, :, 3:] = -skew(RL) @ Jl
        return Xw, D

    def residuals(self, rv, tv, q, Z, jac: bool):
        """Whitened residuals (n_obs, 2), depths (n_obs,) [, d/d(camera) (n_obs, 2, npc), d/d(structure)]
        for poses rv, tv (n_cam, 3), intrinsic vectors q (n_cam, m) and structures Z."""
        c = self.cam
        R = R_from_rvec(rv)
        Rc = R[c]
        Xw, D = self.world_points(Z, jac)
        out = self.intr.project(q, c, Rc, tv[c], Xw, jacobian=jac, intrinsic_jacobian=jac and self.nq > 0,
                                groups=self.groups)
        r = (out[0] - self.p.uv) * self.w[:, None]
        if not jac:
            return r, out[1]
        _, z, J_C, J_t = out
        Jl = left_jacobian_so3(rv)[c]
        JX = J_C @ Rc
        # d p_C / d r = -[R X]x J_l(r)
        RX = np.einsum("kij,kj->ki", Rc, Xw)
        Jpose = np.concatenate([-(J_C @ skew(RX)) @ Jl, J_C], axis=-1)
        if self.nq:
            Jq = J_t @ self.M[c]
            Jc = np.concatenate([Jpose, Jq], axis=-1) * self.w[:, None, None]
        else:
            Jc = Jpose * self.w[:, None, None]
        Jc = Jc * (~self.held_c[c])[:, None, :]
        if D is not None:
            JX = JX @ D
        JX = JX * self.w[:, None, None] * (~self.held_p[self.pt])[:, None, :]
        return r, z, Jc, JX

    def normal_blocks(self, r, Jc, JX, sw):
        """U (n_cam, npc, npc), V (n_pt, b, b), W (n_groups, npc, b), gc (n_cam, npc), gp (n_pt, b)."""
        b = self.b
        Jc = Jc * sw[:, None, None]
        JX = JX * sw[:, None, None]
        r = r * sw[:, None]
        U = np.zeros((self.n_cam, self.npc, self.npc))
        gc = np.zeros((self.n_cam, self.npc))
        for c, k in enumerate(self.by_cam):
            Jk = Jc[k].reshape(-1, self.npc)
            U[c] = Jk.T @ Jk
            gc[c] = Jk.T @ r[k].ravel()
        Vk = np.einsum("kai,kaj->kij", JX, JX).reshape(-1, b * b)
        V = np.stack([np.bincount(self.pt, weights=Vk[:, i], minlength=self.n_pt) for i in range(b * b)], -1)
        V = V.reshape(-1, b, b)
        gk = np.einsum("kai,ka->ki", JX, r)
        gp = np.stack([np.bincount(self.pt, weights=gk[:, i], minlength=self.n_pt) for i in range(b)], -1)
        W = np.einsum("kai,kaj->kij", Jc, JX)
        return U, V, self.group(W), gc, gp

    def group(self, W):
        """Per-observation blocks (n_obs, ...) summed per (structure, camera) group (n_groups, ...)."""
        Wo = W[self.order]
        return Wo if self.trivial_groups else np.add.reduceat(Wo, self.starts, axis=0)

    def reduced(self, U, Vinv, W):
        """Reduced camera matrix S = U - W V^-1 W^T, dense (n_cam * npc)^2, and Y = W V^-1 per group."""
        Y = W @ Vinv[self.g_struct]
        n = self.npc
        S = np.zeros((self.n_cam * n, self.n_cam * n))
        for c in range(self.n_cam):
            S[c * n:(c + 1) * n, c * n:(c + 1) * n] = U[c]
        for ci, cj, ki, kj in self.pairs:
            blk = Y[ki].transpose(1, 0, 2).reshape(n, -1) @ W[kj].transpose(1, 0, 2).reshape(n, -1).T
            S[ci * n:(ci + 1) * n, cj * n:(cj + 1) * n] -= blk
            if ci != cj:
                S[cj * n:(cj + 1) * n, ci * n:(ci + 1) * n] -= blk.T
        hc = self.held_c.ravel()
        S[hc, :] = 0.0
        S[:, hc] = 0.0
        S[hc, hc] = 1.0
        return S, Y

    def sum_by_struct(self, v):
        """Sum per-observation vectors (n_obs, b) by structure: (n_pt, b)."""
        return np.stack([np.bincount(self.pt, weights=v[:, i], minlength=self.n_pt) for i in range(v.shape[1])], -1)

    def n_free(self) -> int:
        return int((~self.held_c).sum() + (~self.held_p).sum())


def _invb(V: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Inverse of the structure blocks V (n, b, b) with held dimensions (n, b) pinned (no step)."""
    V = V.copy()
    V[held[:, :, None] | held[:, None, :]] = 0.0
    d = np.einsum("nii->ni", V)
    d[held] = 1.0
    bad = np.abs(np.linalg.det(V)) < 1e-300
    V[bad] = np.eye(V.shape[-1]) * 1e300  # unobservable structure: no step
    return np.linalg.inv(V)


def _solve_spd(S: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve the (symmetric positive definite) reduced system after Jacobi equilibration."""
    d = np.sqrt(np.maximum(np.diag(S), 1e-300))
    Se = S / d[:, None] / d[None, :]
    try:
        L = np.linalg.cholesky(Se)
        y = np.linalg.solve(L.T, np.linalg.solve(L, b / d))
    except np.linalg.LinAlgError:
        y = np.linalg.lstsq(Se, b / d, rcond=None)[0]
    return y / d


def _struct0(prob: BundleProblem, P: _Problem) -> np.ndarray:
    Z = np.zeros((P.n_pt, P.b))
    Z[:, :3] = np.asarray(prob.X, float)
    if P.b == 6 and prob.body_rvec is not None:
        Z[:, 3:] = np.asarray(prob.body_rvec, float)
    return Z


def _schur_lm(prob: BundleProblem, P: _Problem, loss: str, c: float, max_iter: int, ftol: float, xtol: float):
    """Levenberg-Marquardt with the Schur complement on the structure and IRLS robust weights.

    Triggs et al. 2000, Sec. 6.1 (reduced camera system), Marquardt damping of the diagonal,
    Nielsen's update of lambda (Madsen, Nielsen, Tingleff, Methods for non-linear least squares
    problems, DTU, 2004, Eq. 3.15).
    """
    rv, tv = np.array(prob.rvec, float), np.array(prob.tvec, float)
    q = P.intr.theta.copy()
    Z = _struct0(prob, P)
    npc, b = P.npc, P.b
    r, z = P.residuals(rv, tv, q, Z, False)
    rho, _ = _robust(np.sum(r * r, axis=1), loss, c)
    cost = 0.5 * float(np.sum(rho))
    lam, nu = 1e-3, 2.0
    it = 0
    message = "maximum number of iterations reached"
    status = 0
    n_evals = 1
    for it in range(1, max_iter + 1):
        r, z, Jc, JX = P.residuals(rv, tv, q, Z, True)
        _, wt = _robust(np.sum(r * r, axis=1), loss, c)
        U, V, W, gc, gp = P.normal_blocks(r, Jc, JX, np.sqrt(wt))
        improved = False
        while True:
            Ud = U + lam * np.einsum("cii->ci", U)[:, :, None] * np.eye(npc)
            Vd = V + lam * np.einsum("pii->pi", V)[:, :, None] * np.eye(b)
            Vinv = _invb(Vd, P.held_p)
            S, Y = P.reduced(Ud, Vinv, W)
            bp = -gp
            yb = (Y @ bp[P.g_struct][:, :, None])[:, :, 0]
            red = -gc - np.stack([np.bincount(P.g_cam, weights=yb[:, i], minlength=P.n_cam) for i in range(npc)], -1)
            red = red.ravel()
            red[P.held_c.ravel()] = 0.0
            dc = _solve_spd(S, red).reshape(P.n_cam, npc)
            dc[P.held_c] = 0.0
            wd = np.einsum("kia,ki->ka", W, dc[P.g_cam])
            wsum = np.stack([np.bincount(P.g_struct, weights=wd[:, i], minlength=P.n_pt) for i in range(b)], -1)
            dp = np.einsum("pij,pj->pi", Vinv, bp - wsum)
            dp[P.held_p] = 0.0
            rv2, tv2 = rv + dc[:, :3], tv + dc[:, 3:6]
            q2 = P.update_intrinsics(q, dc[:, 6:])
            Z2 = Z + dp
            r2, _ = P.residuals(rv2, tv2, q2, Z2, False)
            n_evals += 1
            rho2, _ = _robust(np.sum(r2 * r2, axis=1), loss, c)
            cost2 = 0.5 * float(np.sum(rho2))
            step = np.concatenate([dc.ravel(), dp.ravel()])
            pred = -0.5 * float(np.dot(np.concatenate([gc.ravel(), gp.ravel()]), step))
            if np.isfinite(cost2) and cost2 < cost:
                rel = (cost - cost2) / max(cost, 1e-300)
                gain = (cost - cost2) / pred if pred > 0 else 1.0
                rv, tv, q, Z = rv2, tv2, q2, Z2
                cost = cost2
                log.debug("iter %d cost %.9g lambda %.3g", it, cost, lam)
                lam *= max(1.0 / 3.0, 1 - (2 * min(gain, 1.0) - 1) ** 3)
                nu = 2.0
                improved = True
                xs = np.sqrt(np.sum(rv**2) + np.sum(tv**2) + np.sum(Z**2)) + 1e-12
                if rel < ftol or np.linalg.norm(step) < xtol * xs:
                    message = "converged: relative cost decrease below ftol" if rel < ftol else "converged: step below xtol"
                    status = 1
                break
            lam *= nu
            nu *= 2.0
            if lam > 1e16:
                break
        if status:
            break
        if not improved:
            status = 2
            message = "converged: no further decrease (damping at its limit)"
            break
    body_rvec = Z[:, 3:].copy() if b == 6 else None
    return rv, tv, q, Z[:, :3].copy(), body_rvec, {"iterations": it, "function_evaluations": n_evals, "cost": cost,
                                                   "status": status, "message": message, "success": status > 0,
                                                   "final_lambda": lam}


def bundle_adjust(prob: BundleProblem, *, loss: str = "huber", f_scale: float = 1.5, solver: str = "schur-lm",
                  max_iter: int = 50, ftol: float = 1e-9, xtol: float = 1e-12, covariance: bool = True,
                  covariance_points=None) -> tuple[BundleResult, BundleInfo]:
    """Run the bundle adjustment.

    Parameters
    ----------
    prob : the problem (initial values, observations, what is free and what is held).
    loss : robust loss on the whitened error norm of each observation ('linear', 'huber',
        'soft_l1', 'cauchy').
    f_scale : where the robust loss turns, in units of sigma [1].
    solver : 'schur-lm' (Levenberg-Marquardt on the reduced camera system, the default),
        'scipy' (``least_squares`` trf + LSMR with the analytic sparse Jacobian), 'scipy-sparse-fd'
        (``least_squares`` with finite differences over ``jac_sparsity``), or 'scipy-dense'
        (``least_squares`` with a dense finite-difference Jacobian: the plain baseline, small
        problems only). The scipy solvers use scipy's own loss of the same name.
    max_iter : most iterations (Jacobian evaluations for schur-lm, function evaluations for scipy).
    covariance : compute the covariance of the camera parameters (always by the Schur complement).
    covariance_points : point indices whose joint covariance with the cameras is wanted
        (reference targets for the datum).

    Returns
    -------
    (BundleResult, BundleInfo): refined parameters, residuals [px] and covariances; how it went.
    """
    solvers = ("schur-lm", "scipy", "scipy-sparse-fd", "scipy-dense")
    if solver not in solvers:
        raise ValueError(f"solver must be one of {solvers}, got {solver!r}")
    _robust(np.ones(1), loss, f_scale)  # validates the loss name
    P = _Problem(prob)
    t0 = time.perf_counter()
    if solver == "schur-lm":
        rv, tv, q, X, body_rvec, info = _schur_lm(prob, P, loss, f_scale, max_iter, ftol, xtol)
    else:
        if P.b != 3:
            raise ValueError(f"solver {solver!r} handles points only, not rigid bodies; use 'schur-lm'")
        rv, tv, q, X, info = _scipy(prob, P, loss, f_scale, solver, max_iter, ftol, xtol)
        body_rvec = None
    Z = np.zeros((P.n_pt, P.b))
    Z[:, :3] = X
    if body_rvec is not None:
        Z[:, 3:] = body_rvec
    info["time_s"] = time.perf_counter() - t0
    info["solver"] = solver
    info["loss"] = loss
    r, z = P.residuals(rv, tv, q, Z, False)
    res_px = r / P.w[:, None]
    n_params = P.n_free()
    n_res = r.size
    chi2 = float(np.sum(r * r))
    info.update(n_params=n_params, n_residuals=n_res, chi2=chi2, dof=max(n_res - n_params, 1),
                behind_camera=int(np.sum(z <= 0)))
    info["variance_factor"] = chi2 / info["dof"]
    info["stop"] = info.pop("message")
    info = BundleInfo(**info)
    intr = NetworkIntrinsics(P.intr.models, q, P.intr.n_theta, P.intr.limit)
    cams = None
    if prob.cameras is not None:
        from cabletrack.geometry.transforms import T_from_rvec_tvec

        cams = [cm.with_intrinsics(q[i, : cm.intrinsics.size]).with_pose(T_from_rvec_tvec(rv[i], tv[i]))
                for i, cm in enumerate(prob.cameras)]
    out = BundleResult(rv, tv, X, intr.q(), P.aspect.copy(), res_px, body_rvec=body_rvec, intrinsics=q,
                       cameras=cams)
    if covariance:
        _covariance(out, P, rv, tv, q, Z, loss, f_scale, covariance_points, info.variance_factor)
    return out, info


def _scipy(prob, P: _Problem, loss, c, solver, max_iter, ftol, xtol):
    free_c = ~P.held_c
    free_p = ~P.held_p[:, 0]
    rv0, tv0, X0 = (np.array(a, float) for a in (prob.rvec, prob.tvec, prob.X))
    q0 = P.intr.theta.copy()
    v0 = np.take_along_axis(q0, P.qcol, axis=1)  # the free intrinsics' values (scipy scales x by them)

    def unpack(x):
        cp = np.concatenate([rv0, tv0, v0], axis=1)
        nc = int(free_c.sum())
        cp[free_c] = x[:nc]
        X = X0.copy()
        X[free_p] = x[nc:].reshape(-1, 3)
        return cp[:, :3], cp[:, 3:6], P.update_intrinsics(q0, cp[:, 6:] - v0), X

    cp0 = np.concatenate([rv0, tv0, v0], axis=1)
    x0 = np.concatenate([cp0[free_c], X0[free_p].ravel()])
    ccols = np.full(P.held_c.shape, -1)
    ccols[free_c] = np.arange(int(free_c.sum()))
    pcols = np.full((P.n_pt, 3), -1)
    pcols[free_p] = int(free_c.sum()) + np.arange(3 * int(free_p.sum())).reshape(-1, 3)
    cols = np.concatenate([ccols[P.cam], pcols[P.pt]], axis=1)
    cols = np.broadcast_to(cols[:, None, :], (len(P.cam), 2, cols.shape[1]))
    rows = np.broadcast_to((2 * np.arange(len(P.cam)))[:, None, None] + np.arange(2)[None, :, None], cols.shape)
    mask = cols >= 0
    shape = (2 * len(P.cam), len(x0))

    def fun(x):
        return P.residuals(*unpack(x), False)[0].ravel()

    def jac(x):
        _, _, Jc, JX = P.residuals(*unpack(x), True)
        data = np.concatenate([Jc, JX], axis=-1)
        return sp.csr_matrix((data[mask], (rows[mask], cols[mask])), shape=shape)

    kw = dict(loss=loss, f_scale=c, max_nfev=max_iter, ftol=ftol, xtol=xtol, gtol=1e-12, method="trf", x_scale="jac")
    if solver == "scipy":
        sol = least_squares(fun, x0, jac=jac, tr_solver="lsmr", **kw)
    elif solver == "scipy-sparse-fd":
        pattern = sp.csr_matrix((np.ones(int(mask.sum())), (rows[mask], cols[mask])), shape=shape)
        sol = least_squares(fun, x0, jac_sparsity=pattern, tr_solver="lsmr", **kw)
    else:
        sol = least_squares(fun, x0, jac="2-point", tr_solver="exact", **kw)
    rv, tv, q, X = unpack(sol.x)
    return rv, tv, q, X, {"iterations": int(sol.nfev), "function_evaluations": int(sol.nfev), "cost": float(sol.cost),
                          "status": int(sol.status), "message": str(sol.message), "success": bool(sol.status > 0)}


def _covariance(out: BundleResult, P: _Problem, rv, tv, q, X, loss, c, keep_points, s2: float) -> None:
    """Covariance by the Schur complement (Triggs et al. 2000, Sec. 6): Sigma_cc = S^-1,
    Sigma_cp = -S^-1 W V^-1, Sigma_pp = V^-1 + V^-1 W^T S^-1 W V^-1, times the variance factor.
    Robust weights at the solution are kept (down-weighted observations count less)."""
    r, z, Jc, JX = P.residuals(rv, tv, q, X, True)
    _, wt = _robust(np.sum(r * r, axis=1), loss, c)
    U, V, W, _, _ = P.normal_blocks(r, Jc, JX, np.sqrt(wt))
    Vinv = _invb(V, P.held_p)
    S, Y = P.reduced(U, Vinv, W)
    try:
        Scc = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        log.warning("reduced camera matrix is singular: no covariance")
        return
    hc = P.held_c.ravel()
    Scc[hc, :] = 0.0
    Scc[:, hc] = 0.0
    npc = P.npc
    keep = np.asarray([] if keep_points is None else keep_points, dtype=int)
    nk = len(keep)
    N = P.n_cam * npc
    cov = np.zeros((N + 3 * nk, N + 3 * nk))
    cov[:N, :N] = Scc
    Wp = np.zeros((nk, N, P.b))
    for i, p in enumerate(keep):
        for cc in range(P.n_cam):
            g = P.Ag[p, cc]
            if g >= 0:
                Wp[i, cc * npc:(cc + 1) * npc] += W[g]
    Vinv = Vinv[:, :, :3] if P.b == 6 else Vinv  # positions only (the kept structures are points)
    Wp = Wp @ np.concatenate([np.eye(3), np.zeros((P.b - 3, 3))]) if P.b == 6 else Wp
    Vi = {int(p): _invb(V[p:p + 1, :3, :3], P.held_p[p:p + 1, :3])[0] for p in keep}
    for i, p in enumerate(keep):
        G = -Scc @ Wp[i] @ Vi[int(p)]  # (N, 3) Sigma_cp
        cov[:N, N + 3 * i:N + 3 * i + 3] = G
        cov[N + 3 * i:N + 3 * i + 3, :N] = G.T
    for i, p in enumerate(keep):
        for j, p2 in enumerate(keep):
            blk = Vi[int(p)] @ Wp[i].T @ Scc @ Wp[j] @ Vi[int(p2)]
            if i == j:
                blk = blk + Vi[int(p)]
            cov[N + 3 * i:N + 3 * i + 3, N + 3 * j:N + 3 * j + 3] = blk
    cov *= s2
    out.cov_joint = cov
    out.cov_cameras = np.stack([cov[c * npc:(c + 1) * npc, c * npc:(c + 1) * npc] for c in range(P.n_cam)])
    out.param_index = {"per_camera": npc, "camera_block": lambda cc: slice(cc * npc, (cc + 1) * npc),
                       "points": {int(p): slice(N + 3 * i, N + 3 * i + 3) for i, p in enumerate(keep)}}

"""Camera models: projection with analytic Jacobians, unprojection to unit rays, validity masks.

Three models, one calling convention (frames and notation: docs/conventions.md; camera frame C is
OpenCV's, x right, y down, z forward; pixels have their origin at the centre of the top-left pixel):

``pinhole``
    OpenCV's pinhole camera with radial and tangential distortion [1], coefficients in OpenCV's
    order ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])`` (4, 5 or 8; 8 is ``CALIB_RATIONAL_MODEL``)::

        x = X/Z, y = Y/Z, r2 = x^2 + y^2
        radial = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
        x' = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
        y' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
        (u, v) = K[:2, :2] (x', y') + K[:2, 2]

    Valid field: Z > 0 and r below the first radius where the radial map r -> r radial(r^2)
    stops increasing (beyond it the polynomial folds back and one pixel has two rays), and no
    further than r = max(20, 4 x the image's largest normalised radius).

``fisheye``
    OpenCV's fisheye model, the equidistant Kannala-Brandt polynomial with 4 coefficients [2]::

        theta = angle of the ray from the optical axis
        theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
        (u, v) = K[:2, :2] theta_d (X, Y) / sqrt(X^2 + Y^2) + K[:2, 2]

    (K[0, 1] = fx alpha is OpenCV's skew.) Valid field: theta up to ``theta_max``, the smallest of
    pi/2 (OpenCV's model works with X/Z), the first angle where theta_d stops increasing, and an
    optional user limit.

``omnidir``
    Scaramuzza's polynomial omnidirectional model [3], the model of MATLAB's fisheye calibration
    (``fisheyeIntrinsics``) [4]. A sensor point (u', v') at radius rho sees the ray
    ``(u', v', a0 + a2 rho^2 + a3 rho^3 + a4 rho^4)``, and pixels are ``[c d; e 1] (u', v') + centre``.
    cabletrack stores it normalised by a0 so that the camera matrix is the model's local pinhole::

        K = [[a0 c, a0 d, cx], [a0 e, a0, cy], [0, 0, 1]]
        distortion_coefficients = (b2, b3, b4, ...),  b_k = a_k a0^(k-1)
        (x_n, y_n) = K[:2, :2]^-1 ((u, v) - (cx, cy)),  rho_n = |(x_n, y_n)|
        ray ~ (x_n, y_n, 1 + b2 rho_n^2 + b3 rho_n^3 + b4 rho_n^4 + ...)

    Unprojection is closed form; projection solves theta(rho_n) = theta by safeguarded Newton.
    ``omnidir_from_matlab`` and ``matlab_from_omnidir`` convert (MATLAB's pixels are 1-based: its
    distortion centre is ours + 1). Valid field: rho_n up to the first radius where the ray angle
    stops increasing, and no further than 4 times the image's largest normalised radius (beyond
    it the polynomial is an extrapolation).

One projection core, ``project_intrinsics(model, theta, p_C)``, computes every model's pixels and
Jacobians from an intrinsic vector ``theta`` (``intrinsic_names``: fx fy cx cy skew [e], then the
coefficients above), batched over points and cameras (one vector per point); ``CameraModel``
(one camera) and ``CameraSet`` (many, grouped by model) call it, and so do the pose solver, the
bundle adjustment and the intrinsic calibration.

Jacobians: ``J_point`` is d(u, v)/d(p_W) (..., 2, 3) [px/m]; ``J_pose`` is d(u, v)/d(dr, dt)
(..., 2, 6) for the left perturbation of T_C_W, ``R_C_W = exp([dr]x) R_hat``, ``t_C_W = t_hat + dt``
(docs/conventions.md), in [px/rad] and [px/m]; ``J_intrinsics`` is d(u, v)/d(theta) (..., 2, m).

Points outside the valid field (behind the camera, beyond the field limit, at the projection
centre, non-finite) get ``valid = False`` and NaN pixels and Jacobians.

References
----------
[1] G. Bradski, "The OpenCV Library", Dr. Dobb's Journal of Software Tools, 2000; OpenCV
    documentation, "Camera Calibration and 3D Reconstruction" (calib3d), pinhole model equations.
[2] J. Kannala and S. S. Brandt, "A generic camera model and calibration method for conventional,
    wide-angle, and fish-eye lenses", IEEE TPAMI 28(8):1335-1340, 2006, doi:10.1109/TPAMI.2006.153;
    OpenCV documentation, "Fisheye camera model" (cv::fisheye).
[3] D. Scaramuzza, A. Martinelli and R. Siegwart, "A Toolbox for Easily Calibrating Omnidirectional
    Cameras", IEEE/RSJ IROS 2006, pp. 5695-5701, doi:10.1109/IROS.2006.282372.
[4] MathWorks, Computer Vision Toolbox documentation, "Fisheye Calibration Basics" and
    ``fisheyeIntrinsics`` (MappingCoefficients [a0 a2 a3 a4], StretchMatrix [c d; e 1],
    DistortionCenter).
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np

from cabletrack.geometry import skew

MODELS = ("pinhole", "fisheye", "omnidir")
_PINHOLE_NCOEF = (0, 4, 5, 8)
_OMNIDIR_MAX = 8
_NEWTON_ITERS = 60


def _poly(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sum_k c[k] x^k (Horner), c lowest order first."""
    out = np.zeros_like(x) + c[-1]
    for a in c[-2::-1]:
        out = out * x + a
    return out


def _dpoly(c: np.ndarray) -> np.ndarray:
    return (c[1:] * np.arange(1, len(c))) if len(c) > 1 else np.zeros(1)


def _safe_monotone_solve(f, df, target, lo, hi, x0, tol=1e-15, iters=_NEWTON_ITERS, rows: bool = False):
    """Solve f(x) = target for increasing f on [lo, hi], elementwise (Newton with bisection safeguard).

    Works on the not-yet-converged elements only. Returns (x, converged); ``target`` must lie in
    [f(lo), f(hi)] for convergence. With ``rows``, f and df are called as ``f(x, idx)`` with the
    flat indices of the elements (per-element coefficients: a stack of cameras).
    """
    if not rows:
        f0, df0 = f, df
        f, df = (lambda x, i: f0(x)), (lambda x, i: df0(x))
    target = np.asarray(target, dtype=float)
    shape = target.shape
    t = target.ravel()
    lo = np.broadcast_to(np.asarray(lo, dtype=float), shape).ravel().copy()
    hi = np.broadcast_to(np.asarray(hi, dtype=float), shape).ravel().copy()
    x = np.clip(np.broadcast_to(np.asarray(x0, dtype=float), shape).ravel(), lo, hi)
    thr = tol * np.maximum(1.0, np.abs(t))
    act = np.arange(t.size)
    for _ in range(iters):
        if act.size == 0:
            break
        xa = x[act]
        fx = f(xa, act) - t[act]
        done = np.abs(fx) <= thr[act]
        la = np.where(fx < 0, xa, lo[act])
        ha = np.where(fx > 0, xa, hi[act])
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = xa - fx / df(xa, act)
        bad = ~np.isfinite(xn) | (xn <= la) | (xn >= ha)
        xn = np.where(bad, 0.5 * (la + ha), xn)
        x[act] = np.where(done, xa, xn)
        lo[act], hi[act] = la, ha
        act = act[~done]
    with np.errstate(invalid="ignore"):
        ok = np.abs(f(x, np.arange(t.size)) - t) <= 1e-12 * np.maximum(1.0, np.abs(t))
    return x.reshape(shape), ok.reshape(shape)


# ---------------------------------------------------------------------- the projection core
_DIST_NAMES = {"pinhole": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
               "fisheye": ("k1", "k2", "k3", "k4"),
               "omnidir": tuple(f"b{k}" for k in range(2, 2 + _OMNIDIR_MAX))}
_N_LINEAR = {"pinhole": 5, "fisheye": 5, "omnidir": 6}


def intrinsic_names(model: str, n_dist: int | None = None) -> tuple[str, ...]:
    """Names of a model's intrinsic parameter vector, in order.

    ``fx = K[0, 0], fy = K[1, 1], cx = K[0, 2], cy = K[1, 2], skew = K[0, 1]`` [px] (and for
    ``omnidir`` ``e = K[1, 0]`` [px], MATLAB's stretch), then the distortion coefficients in the
    model's own order [1]: pinhole ``k1 k2 p1 p2 [k3 [k4 k5 k6]]``, fisheye ``k1 k2 k3 k4``,
    omnidir ``b2 b3 ...``. ``n_dist`` is the number of coefficients (default: the most).
    """
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}; expected one of {MODELS}")
    d = _DIST_NAMES[model]
    n = len(d) if n_dist is None else int(n_dist)
    return ("fx", "fy", "cx", "cy", "skew") + (("e",) if model == "omnidir" else ()) + d[:n]


def _rowpoly(C: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sum_k C[:, k] x^k per row (Horner), C (n or 1, m) lowest order first, x (n,)."""
    out = np.zeros_like(x) + C[:, -1]
    for k in range(C.shape[1] - 2, -1, -1):
        out = out * x + C[:, k]
    return out


def _rowdpoly(C: np.ndarray) -> np.ndarray:
    return C[:, 1:] * np.arange(1, C.shape[1]) if C.shape[1] > 1 else np.zeros((C.shape[0], 1))


def project_intrinsics(model: str, theta, p_C, *, limit=None, jacobian: bool = False, intrinsic_jacobian: bool = True):
    """The projection of every camera model: points in C through intrinsic vectors, with Jacobians.

    This is the only place where cabletrack computes distortion; ``CameraModel``, ``CameraSet``,
    the pose solver, the bundle adjustment and the intrinsic calibration all call it.

    Parameters
    ----------
    model : 'pinhole' | 'fisheye' | 'omnidir'
    theta : (n, m) or (m,) intrinsic vectors (``intrinsic_names(model, m - 5 [- 1])``), one per
        point or one for all [px, 1].
    p_C : (n, 3) points in the camera frame [m].
    limit : (n,) or scalar, the valid field: the largest normalised radius ``r = |(X, Y)| / Z``
        (pinhole), the largest ray angle ``theta_max`` [rad] (fisheye), the largest normalised
        sensor radius ``rho_n`` (omnidir, required: it brackets the solve); None: pinhole Z > 0,
        fisheye theta < pi/2.
    jacobian : also return d(uv)/d(p_C) (n, 2, 3) [px/m] and d(uv)/d(theta) (n, 2, m).
    intrinsic_jacobian : with ``jacobian``, whether d(uv)/d(theta) is computed (else None).

    Returns
    -------
    uv (n, 2) [px], valid (n,) bool[, J_C, J_theta]. ``uv`` and the Jacobians are not masked:
    where ``valid`` is False they are whatever the model's formula gives (the bundle adjustment
    keeps them, as any least-squares solver does), or NaN for non-finite input.
    """
    p = np.asarray(p_C, dtype=float).reshape(-1, 3)
    pr = theta if isinstance(theta, _Prepared) else _Prepared(model, theta)
    fx, fy, cx, cy, sk, e = pr.lin
    nl = _N_LINEAR[model]
    X, Y, Z = p[:, 0], p[:, 1], p[:, 2]
    finite = np.isfinite(X + Y + Z)  # false where any is NaN or infinite
    if model == "pinhole":
        # no error state needed: the depth is clamped away from zero, NaN propagates silently
        xd, yd, valid, Jd, Jk = _pinhole_core(pr, X, Y, Z, finite, limit, jacobian, jacobian and intrinsic_jacobian)
        u = fx * xd + sk * yd + cx
        v = fy * yd + cy
    else:
        with np.errstate(all="ignore"):
            xd, yd, valid, Jd, Jk = _radial_core(model, pr.D, X, Y, Z, finite, limit, jacobian)
            u = fx * xd + sk * yd + cx
            v = (e * xd + fy * yd + cy) if model == "omnidir" else fy * yd + cy
    uv = np.stack([u, v], axis=-1)
    if not jacobian:
        return uv, valid
    n = len(p)
    A = pr.A if pr.A.shape[0] == n or pr.A.shape[0] == 1 else np.broadcast_to(pr.A, (n, 2, 2))
    J_C = A @ Jd
    if not intrinsic_jacobian:
        return uv, valid, J_C, None
    th = pr.theta
    Jt = np.zeros((n, 2, th.shape[1]))
    Jt[:, 0, 0] = xd
    Jt[:, 1, 1] = yd
    Jt[:, 0, 2] = 1.0
    Jt[:, 1, 3] = 1.0
    Jt[:, 0, 4] = yd
    if model == "omnidir":
        Jt[:, 1, 5] = xd
    if Jk is not None and Jk.shape[-1]:
        Jt[:, :, nl:] = A @ Jk
    return uv, valid, J_C, Jt


class _Prepared:
    """Intrinsic vectors (n, m) split into the contiguous columns the core uses (a camera set caches them)."""

    def __init__(self, model: str, theta):
        th = np.atleast_2d(np.asarray(theta, dtype=float))
        self.theta = th
        nl = _N_LINEAR[model]
        col = [th[:, i] for i in range(th.shape[1])]  # views: a bundle prepares fresh vectors every call
        zero = np.zeros(th.shape[0])
        self.lin = (col[0], col[1], col[2], col[3], col[4], col[5] if model == "omnidir" else zero)
        self.D = th[:, nl:]
        self.nd = th.shape[1] - nl
        if model == "pinhole":
            self.k = col[nl:] + [zero] * (8 - self.nd)
        self._A = None

    @property
    def A(self) -> np.ndarray:
        """(n, 2, 2) the upper-left block of K (only the Jacobians need it)."""
        if self._A is None:
            A = np.empty((self.theta.shape[0], 2, 2))
            A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1] = self.lin[0], self.lin[4], self.lin[5], self.lin[1]
            self._A = A
        return self._A


def _pinhole_core(pr, X, Y, Z, finite, limit, jac, jk=True):
    """OpenCV's radial-tangential distortion [1]: normalised (x', y'), validity, d(x', y')/d(p_C), d/d(k)."""
    nd = pr.nd
    k1, k2, p1, p2, k3, k4, k5, k6 = pr.k
    zs = np.where(np.abs(Z) < 1e-12, 1e-12, Z)
    x, y = X / zs, Y / zs
    r2 = x * x + y * y
    valid = finite & (Z > 0)
    if limit is not None:
        valid &= r2 <= np.asarray(limit, dtype=float) ** 2
    n = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    m = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rad = n / m
    xy2 = 2 * x * y
    xd = x * rad + p1 * xy2 + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + p2 * xy2
    if not jac:
        return xd, yd, valid, None, None
    dn = k1 + r2 * (2 * k2 + 3 * r2 * k3)
    dm = k4 + r2 * (2 * k5 + 3 * r2 * k6)
    drad = (dn * m - n * dm) / (m * m)  # d rad / d r2
    off = xy2 * drad + 2 * p1 * x + 2 * p2 * y
    iz = 1.0 / zs
    a = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    d = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    J = np.empty((len(x), 2, 3))  # d(x', y')/d(x, y) @ d(x, y)/d(p_C)
    J[:, 0, 0] = a * iz
    J[:, 0, 1] = off * iz
    J[:, 0, 2] = -(a * x + off * y) * iz
    J[:, 1, 0] = off * iz
    J[:, 1, 1] = d * iz
    J[:, 1, 2] = -(off * x + d * y) * iz
    if not jk:
        return xd, yd, valid, J, None
    Jk = np.zeros((len(x), 2, nd))
    cols = {0: r2 / m, 1: r2 * r2 / m, 4: r2 ** 3 / m, 5: -rad * r2 / m, 6: -rad * r2 ** 2 / m, 7: -rad * r2 ** 3 / m}
    for i, dr in cols.items():
        if i < nd:
            Jk[:, 0, i] = x * dr
            Jk[:, 1, i] = y * dr
    if nd >= 4:
        Jk[:, 0, 2], Jk[:, 1, 2] = xy2, r2 + 2 * y * y
        Jk[:, 0, 3], Jk[:, 1, 3] = r2 + 2 * x * x, xy2
    return xd, yd, valid, J, Jk


def _radial_core(model, D, X, Y, Z, finite, limit, jac):
    """The radial models: rho(theta) of the ray angle, (x', y') = rho (X, Y) / |(X, Y)|."""
    r = np.hypot(X, Y)
    norm = np.hypot(r, Z)
    ang = np.arctan2(r, Z)
    valid = finite & (norm > 0)
    nrow = max(len(X), D.shape[0])
    if model == "fisheye":
        kb = np.ones((D.shape[0], 5))
        kb[:, 1:1 + D.shape[1]] = D
        t2 = ang * ang
        rho = ang * _rowpoly(kb, t2)  # [2] theta_d = theta (1 + k1 theta^2 + ...)
        drho = _rowpoly(kb * np.arange(1, 10, 2), t2)
        lim = math.pi / 2 * (1 - 1e-9) if limit is None else np.asarray(limit, dtype=float)
        valid &= ang <= lim
    else:
        if limit is None:
            raise ValueError("the omnidir projection needs its field limit rho_max (it brackets the solve)")
        G = np.zeros((D.shape[0], D.shape[1] + 2))
        G[:, 0] = 1.0
        G[:, 2:] = D
        dG = _rowdpoly(G)
        Gr = np.broadcast_to(G, (nrow, G.shape[1]))
        dGr = np.broadcast_to(dG, (nrow, dG.shape[1]))
        lim = np.broadcast_to(np.asarray(limit, dtype=float), (nrow,))

        def f(x, i):
            return np.arctan2(x, _rowpoly(Gr[i], x))

        def df(x, i):
            g, dg = _rowpoly(Gr[i], x), _rowpoly(dGr[i], x)
            return (g - x * dg) / (x * x + g * g)

        idx = np.arange(nrow)
        t_lim = f(lim, idx)
        valid &= ang <= t_lim
        a = np.where(np.isfinite(ang), np.minimum(ang, t_lim), 0.0)
        x0 = np.minimum(np.tan(np.minimum(a, 1.2)), lim)  # the model is the pinhole near the axis
        rho, _ = _safe_monotone_solve(f, df, a, 0.0, lim, x0, rows=True)
        g = _rowpoly(Gr, rho)
        drho = 1.0 / df(rho, idx)
    on_axis = r == 0
    rs = np.where(on_axis, 1.0, r)
    zpos = np.where(on_axis & (Z > 0), Z, 1.0)
    s = np.where(on_axis, drho / zpos, rho / rs)  # rho / r, its limit drho(0) / Z on the axis
    xd, yd = s * X, s * Y
    if not jac:
        return xd, yd, valid, None, None
    q = np.stack([np.where(on_axis, 1.0, X / rs), np.where(on_axis, 0.0, Y / rs)], axis=-1)
    n2 = np.where(norm > 0, norm * norm, 1.0)
    a = drho * Z / n2  # coefficient of q q^T
    qqT = q[:, :, None] * q[:, None, :]
    J = np.zeros((len(X), 2, 3))
    J[:, :, :2] = a[:, None, None] * qqT + s[:, None, None] * (np.eye(2) - qqT)
    J[:, :, 2] = -q * (drho * r / n2)[:, None]
    nd = D.shape[1]
    if model == "fisheye":
        # d rho / d k_i = theta^(2 i + 1), i = 1..4
        dk = np.stack([ang ** (2 * i + 3) for i in range(nd)], axis=-1) if nd else np.zeros((len(X), 0))
    else:
        # rho(b) solves atan2(rho, g(rho; b)) = theta: d rho / d b_k = rho^(k+1) / (rho^2 + g^2) * d rho / d theta
        dk = np.stack([rho ** (k + 3) / (rho * rho + g * g) * drho for k in range(nd)], axis=-1) \
            if nd else np.zeros((len(X), 0))
    Jk = q[:, :, None] * dk[:, None, :]
    return xd, yd, valid, J, Jk


class CameraModel:
    """One camera: model, intrinsics, image size and (optionally) its pose ``T_C_W``.

    Parameters
    ----------
    name : str
    model : 'pinhole' | 'fisheye' | 'omnidir'
    width, height : int, image size [px]
    K : (3, 3) camera matrix [px] (for ``omnidir`` the local pinhole, see the module docstring)
    dist : (n,) distortion coefficients in the model's own order
    T_C_W : (4, 4) world-to-camera transform, or None (unknown: identity, ``pose_known`` False)
    theta_max : optional user limit on the ray angle from the optical axis [rad]
    info : dict of extra data (calibration results read from a file...)

    Instances are immutable: use ``replace`` or ``with_pose`` to derive another camera.
    """

    def __init__(self, name: str, model: str, width: int, height: int, K, dist=(), T_C_W=None,
                 *, theta_max: float | None = None, info: dict[str, Any] | None = None):
        if model not in MODELS:
            raise ValueError(f"camera {name!r}: unknown model {model!r}; expected one of {MODELS}")
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"camera {name!r}: image size must be positive, got {width} x {height}")
        K = np.array(K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"camera {name!r}: K must be a finite 3x3 matrix, got shape {K.shape}")
        if not np.allclose(K[2], [0, 0, 1]):
            raise ValueError(f"camera {name!r}: K's last row must be [0, 0, 1], got {K[2].tolist()}")
        if model != "omnidir" and K[1, 0] != 0:
            raise ValueError(f"camera {name!r}: model {model!r} has no K[1, 0] term, got {K[1, 0]}")
        if abs(np.linalg.det(K[:2, :2])) < 1e-12:
            raise ValueError(f"camera {name!r}: K[:2, :2] is singular: {K[:2, :2].tolist()}")
        dist = np.array(dist, dtype=float).ravel()
        if not np.all(np.isfinite(dist)):
            raise ValueError(f"camera {name!r}: distortion coefficients must be finite, got {dist.tolist()}")
        n = dist.size
        if model == "pinhole" and n not in _PINHOLE_NCOEF:
            raise ValueError(f"camera {name!r}: model 'pinhole' takes {_PINHOLE_NCOEF} distortion "
                             f"coefficients (OpenCV order k1 k2 p1 p2 k3 k4 k5 k6), got {n}")
        if model == "fisheye":
            if n not in (0, 4):
                raise ValueError(f"camera {name!r}: model 'fisheye' takes 4 coefficients k1..k4, got {n}")
            dist = dist if n else np.zeros(4)
        if model == "omnidir" and n > _OMNIDIR_MAX:
            raise ValueError(f"camera {name!r}: model 'omnidir' takes at most {_OMNIDIR_MAX} polynomial "
                             f"coefficients (b2, b3, ...), got {n}")
        if T_C_W is None:
            T = np.eye(4)
            pose_known = False
        else:
            T = np.array(T_C_W, dtype=float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValueError(f"camera {name!r}: T_C_W must be a finite 4x4 matrix, got shape {T.shape}")
            R = T[:3, :3]
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                raise ValueError(f"camera {name!r}: T_C_W's rotation is not a rotation matrix")
            pose_known = True
        if theta_max is not None and not 0 < theta_max <= math.pi:
            raise ValueError(f"camera {name!r}: theta_max must be in (0, pi] rad, got {theta_max}")
        for a in (K, dist, T):
            a.setflags(write=False)
        self._name, self._model = str(name), model
        self._width, self._height = int(width), int(height)
        self._K, self._dist, self._T = K, dist, T
        self._pose_known = pose_known
        self._theta_max_user = theta_max
        self.info: dict[str, Any] = dict(info or {})
        self._A = K[:2, :2].copy()
        self._Ainv = np.linalg.inv(self._A)
        self._c = K[:2, 2].copy()
        self._setup_field()
        lin = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]] + ([K[1, 0]] if model == "omnidir" else [])
        self._theta = np.array(lin + list(dist), dtype=float)
        self._theta.setflags(write=False)
        self._prep = _Prepared(model, self._theta)
        self._limit = {"pinhole": getattr(self, "_r_max", None), "fisheye": self._theta_max,
                       "omnidir": getattr(self, "_rho_max", None)}[model]
        if self._limit is not None and not math.isfinite(self._limit):
            self._limit = None

    # ------------------------------------------------------------------ attributes
    name = property(lambda self: self._name)
    model = property(lambda self: self._model)
    width = property(lambda self: self._width)
    height = property(lambda self: self._height)
    K = property(lambda self: self._K, doc="(3, 3) camera matrix [px].")
    dist = property(lambda self: self._dist, doc="(n,) distortion coefficients, the model's own order.")
    T_C_W = property(lambda self: self._T, doc="(4, 4) world-to-camera transform (identity if unknown).")
    pose_known = property(lambda self: self._pose_known)
    image_size = property(lambda self: (self._width, self._height))

    @property
    def centre_W(self) -> np.ndarray:
        """(3,) the projection centre in W, ``-R_C_W^T t_C_W`` [m]."""
        R, t = self._T[:3, :3], self._T[:3, 3]
        return -R.T @ t

    @property
    def intrinsics(self) -> np.ndarray:
        """(m,) the intrinsic parameter vector, named by ``intrinsic_names`` [px, 1]."""
        return self._theta

    @property
    def intrinsic_names(self) -> tuple[str, ...]:
        """Names of ``intrinsics`` (see the module function ``intrinsic_names``)."""
        return intrinsic_names(self.model, self.dist.size)

    @property
    def field_limit(self) -> float | None:
        """The valid field as ``project_intrinsics`` takes it (r_max, theta_max or rho_max), None if unbounded."""
        return self._limit

    def with_intrinsics(self, theta) -> "CameraModel":
        """A copy with the intrinsic vector ``theta`` (m,) (``intrinsic_names`` order)."""
        th = np.asarray(theta, dtype=float).ravel()
        if th.size != self._theta.size:
            raise ValueError(f"camera {self.name!r}: {self.model} takes {self._theta.size} intrinsics "
                             f"{self.intrinsic_names}, got {th.size}")
        nl = _N_LINEAR[self.model]
        K = np.array([[th[0], th[4], th[2]], [th[5] if self.model == "omnidir" else 0.0, th[1], th[3]], [0, 0, 1]])
        return self.replace(K=K, dist=th[nl:])

    @property
    def theta_max(self) -> float:
        """Largest ray angle from the optical axis inside the valid field [rad]."""
        return self._theta_max

    def __repr__(self) -> str:
        return (f"CameraModel(name={self.name!r}, model={self.model!r}, size={self.width}x{self.height}, "
                f"K=[{self.K[0, 0]:.3f}, {self.K[1, 1]:.3f}, {self.K[0, 2]:.3f}, {self.K[1, 2]:.3f}], "
                f"dist={np.round(self.dist, 6).tolist()}, pose_known={self.pose_known})")

    def replace(self, **changes) -> "CameraModel":
        """A copy with some of (name, model, width, height, K, dist, T_C_W, theta_max, info) changed."""
        kw = dict(name=self.name, model=self.model, width=self.width, height=self.height, K=self.K,
                  dist=self.dist, T_C_W=self.T_C_W if self.pose_known else None,
                  theta_max=self._theta_max_user, info=self.info)
        unknown = set(changes) - set(kw)
        if unknown:
            raise ValueError(f"unknown camera attributes {sorted(unknown)}; expected some of {sorted(kw)}")
        kw.update(changes)
        return CameraModel(kw.pop("name"), kw.pop("model"), kw.pop("width"), kw.pop("height"), kw.pop("K"),
                           kw.pop("dist"), kw.pop("T_C_W"), **kw)

    def with_pose(self, T_C_W) -> "CameraModel":
        return self.replace(T_C_W=T_C_W)

    # ------------------------------------------------------------------ field limits
    def _image_max_normalized_radius(self) -> float:
        corners = np.array([[-0.5, -0.5], [self.width - 0.5, -0.5], [-0.5, self.height - 0.5],
                            [self.width - 0.5, self.height - 0.5]])
        xy = (corners - self._c) @ self._Ainv.T
        return float(np.max(np.linalg.norm(xy, axis=1)))

    def _setup_field(self) -> None:
        user = self._theta_max_user if self._theta_max_user is not None else math.pi
        if self.model == "pinhole":
            d = np.zeros(8)
            d[: self.dist.size] = self.dist
            self._k = d
            self._num = np.array([1.0, d[0], d[1], d[4]])
            self._den = np.array([1.0, d[5], d[6], d[7]])
            r_scan = max(20.0, 4.0 * self._image_max_normalized_radius())

            def rd_slope(r):
                r2 = r * r
                n, dn = _poly(self._num, r2), _poly(_dpoly(self._num), r2)
                m, dm = _poly(self._den, r2), _poly(_dpoly(self._den), r2)
                rad = n / m
                return rad + 2 * r2 * (dn * m - n * dm) / (m * m), m

            r_max = _first_nonpositive(lambda r: np.minimum(*rd_slope(r)), r_scan)
            # no further than the scanned radius: beyond it the polynomial is an extrapolation
            r_max = min(r_max, r_scan, math.tan(min(user, math.pi / 2 * (1 - 1e-9))))
            self._r_max = r_max
            self._theta_max = math.atan(r_max) if math.isfinite(r_max) else math.pi / 2
            self._rd_max = float(self._rd(np.array(r_max))) if math.isfinite(r_max) else math.inf
        elif self.model == "fisheye":
            self._kb = np.array([1.0, *self.dist])  # in theta^2
            t_lim = _first_nonpositive(lambda t: self._kb_dthetad(t), math.pi / 2)
            # OpenCV's fisheye works with X/Z: no ray at or beyond 90 degrees.
            self._theta_max = min(t_lim, user, math.pi / 2 * (1 - 1e-9))
            self._rho_max = float(self._kb_thetad(np.array(self._theta_max)))
        else:
            b = np.zeros(self.dist.size + 2)
            b[0] = 1.0
            b[2:] = self.dist
            self._g = b
            self._dg = _dpoly(b)
            rho_cap = 4.0 * self._image_max_normalized_radius()
            rho_lim = _first_nonpositive(lambda r: self._om_dtheta(r), rho_cap)
            rho_lim = min(rho_lim, rho_cap)
            t_lim = float(self._om_theta(np.array(rho_lim)))
            if user < t_lim:
                rho_lim = float(_safe_monotone_solve(self._om_theta, self._om_dtheta, np.array(user), 0.0,
                                                     rho_lim, np.array(rho_lim / 2))[0])
                t_lim = user
            self._rho_max, self._theta_max = rho_lim, t_lim

    # pinhole helpers
    def _rd(self, r):
        r2 = r * r
        return r * _poly(self._num, r2) / _poly(self._den, r2)

    # fisheye helpers
    def _kb_thetad(self, t):
        return t * _poly(self._kb, t * t)

    def _kb_dthetad(self, t):
        t2 = t * t
        return 1 + t2 * (3 * self._kb[1] + t2 * (5 * self._kb[2] + t2 * (7 * self._kb[3] + t2 * 9 * self._kb[4])))

    # omnidir helpers (normalised radius rho)
    def _om_theta(self, rho):
        return np.arctan2(rho, _poly(self._g, rho))

    def _om_dtheta(self, rho):
        g, dg = _poly(self._g, rho), _poly(self._dg, rho)
        return (g - rho * dg) / (rho * rho + g * g)

    # ------------------------------------------------------------------ projection
    def project(self, p_W, jacobians: bool = False, *, within_image: bool = False, intrinsic_jacobian: bool = False):
        """Project world points.

        Parameters
        ----------
        p_W : (..., 3) points in W [m]
        jacobians : also return d(uv)/d(p_W) (..., 2, 3) [px/m] and d(uv)/d(pose) (..., 2, 6)
            over the left perturbation (rotation vector [rad], translation [m]) of T_C_W.
        within_image : also mark invalid the points that land outside the image.
        intrinsic_jacobian : also return d(uv)/d(intrinsics) (..., 2, m) (``intrinsic_names``).

        Returns
        -------
        uv (..., 2) [px], valid (..., ) bool [, J_point (..., 2, 3), J_pose (..., 2, 6)] [, J_intrinsics]
        """
        p_W = _points(p_W)
        R, t = self._T[:3, :3], self._T[:3, 3]
        p_C = p_W @ R.T + t
        if not (jacobians or intrinsic_jacobian):
            return self.project_camera(p_C, within_image=within_image)
        uv, valid, J, Jt = self._project(p_C, True, within_image)
        out = [uv, valid]
        if jacobians:
            # d p_C / d dr = -[R p_W]x ; d p_C / d dt = I
            out += [J @ R, np.concatenate([-(J @ skew(p_C - t)), J], axis=-1)]
        if intrinsic_jacobian:
            out.append(Jt)
        return tuple(out)

    def project_camera(self, p_C, jacobian: bool = False, *, within_image: bool = False,
                       intrinsic_jacobian: bool = False):
        """Project points given in the camera frame C.

        p_C : (..., 3) [m]. Returns uv (..., 2) [px], valid (...,) bool[, J (..., 2, 3) [px/m]]
        [, d(uv)/d(intrinsics) (..., 2, m) (``intrinsic_names``)].
        """
        out = self._project(_points(p_C), jacobian or intrinsic_jacobian, within_image)
        return tuple(out[:2]) + ((out[2],) if jacobian else ()) + ((out[3],) if intrinsic_jacobian else ())

    def _project(self, p_C, jacobian, within_image):
        shape = p_C.shape[:-1]
        out = project_intrinsics(self.model, self._prep, p_C.reshape(-1, 3), limit=self._limit, jacobian=jacobian)
        uv, valid = out[0].reshape(shape + (2,)), out[1].reshape(shape)
        if within_image:
            valid = valid & self.in_image(uv)
        uv = np.where(valid[..., None], uv, np.nan)
        if not jacobian:
            return uv, valid
        m = valid[..., None, None]
        return (uv, valid, np.where(m, out[2].reshape(shape + (2, 3)), np.nan),
                np.where(m, out[3].reshape(shape + (2, self._theta.size)), np.nan))

    def in_image(self, uv, margin_px: float = 0.0) -> np.ndarray:
        """Whether pixels (..., 2) lie inside the image, ``margin_px`` from its border. Returns (...,) bool."""
        uv = np.asarray(uv, dtype=float)
        with np.errstate(invalid="ignore"):
            return ((uv[..., 0] >= -0.5 + margin_px) & (uv[..., 0] <= self.width - 0.5 - margin_px)
                    & (uv[..., 1] >= -0.5 + margin_px) & (uv[..., 1] <= self.height - 0.5 - margin_px))

    def _distort_xy(self, x, y):
        """Pinhole distortion of normalised points (x, y) and its 2x2 Jacobian (a b; c d)."""
        k = self._k
        p1, p2 = k[2], k[3]
        r2 = x * x + y * y
        n, m = _poly(self._num, r2), _poly(self._den, r2)
        rad = n / m
        drad = (_poly(_dpoly(self._num), r2) * m - n * _poly(_dpoly(self._den), r2)) / (m * m)
        xy2 = 2 * x * y
        xd = x * rad + p1 * xy2 + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + p2 * xy2
        off = xy2 * drad + 2 * p1 * x + 2 * p2 * y
        return (xd, yd, rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x, off, off,
                rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x)

    # ------------------------------------------------------------------ unprojection
    def unproject(self, uv):
        """Unit rays in C (..., 3) for pixels (..., 2) [px], and (...,) bool valid.

        Pixels outside the model's valid field (or non-finite) give NaN rays and ``valid`` False.
        """
        uv = np.asarray(uv, dtype=float)
        if uv.shape[-1:] != (2,):
            raise ValueError(f"pixels must have shape (..., 2), got {uv.shape}")
        finite = np.all(np.isfinite(uv), axis=-1)
        xy = (np.where(finite[..., None], uv, 0.0) - self._c) @ self._Ainv.T
        if self.model == "pinhole":
            rays, valid = self._pinhole_undistort(xy)
        elif self.model == "fisheye":
            rho = np.hypot(xy[..., 0], xy[..., 1])
            valid = rho <= self._rho_max * (1 + 1e-12)
            target = np.minimum(rho, self._rho_max)
            theta, ok = _safe_monotone_solve(self._kb_thetad, self._kb_dthetad, target, 0.0, self._theta_max,
                                             target)
            valid &= ok
            rays = _rays_from_theta(theta, xy, rho)
        else:
            rho = np.hypot(xy[..., 0], xy[..., 1])
            valid = rho <= self._rho_max * (1 + 1e-12)
            g = _poly(self._g, rho)
            rays = np.concatenate([xy, g[..., None]], axis=-1)
            rays = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
        valid = valid & finite
        return np.where(valid[..., None], rays, np.nan), valid

    def _pinhole_undistort(self, xy_d):
        k = self._k
        p1, p2 = k[2], k[3]
        rd = np.hypot(xy_d[..., 0], xy_d[..., 1])
        inside = rd <= self._rd_max * (1 + 1e-9) if math.isfinite(self._rd_max) else np.ones(rd.shape, bool)
        hi = self._r_max if math.isfinite(self._r_max) else 1e6
        target = np.minimum(rd, self._rd_max) if math.isfinite(self._rd_max) else rd

        def drd(r):
            r2 = r * r
            n, m = _poly(self._num, r2), _poly(self._den, r2)
            return n / m + 2 * r2 * (_poly(_dpoly(self._num), r2) * m - n * _poly(_dpoly(self._den), r2)) / (m * m)

        r, _ = _safe_monotone_solve(self._rd, drd, target, 0.0, hi, target)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
        xy = xy_d * scale[..., None]
        if p1 != 0 or p2 != 0:  # 2D Newton for the tangential terms, on the unconverged points
            shape = xy.shape
            xy = xy.reshape(-1, 2).copy()
            tgt = xy_d.reshape(-1, 2)
            thr = 1e-15 * np.maximum(1.0, rd.ravel())
            act = np.arange(xy.shape[0])
            conv = np.zeros(xy.shape[0], bool)
            for _ in range(30):
                if act.size == 0:
                    break
                xa, ya = xy[act, 0], xy[act, 1]
                ex, ey, a, b, c, d = self._distort_xy(xa, ya)
                err = np.stack([ex, ey], axis=-1) - tgt[act]
                done = np.max(np.abs(err), axis=-1) <= thr[act]
                conv[act[done]] = True
                det = a * d - b * c
                with np.errstate(divide="ignore", invalid="ignore"):
                    sx = (d * err[:, 0] - b * err[:, 1]) / det
                    sy = (-c * err[:, 0] + a * err[:, 1]) / det
                step = np.stack([sx, sy], axis=-1)
                step = np.where(np.isfinite(step) & ~done[:, None], step, 0.0)
                xy[act] -= step
                act = act[~done]
            pc = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=-1)
            f = (project_intrinsics("pinhole", [1.0, 1.0, 0.0, 0.0, 0.0, *self.dist], pc)[0])
            conv = np.max(np.abs(f - tgt), axis=-1) < 1e-12 * np.maximum(1.0, rd.ravel())
            xy = xy.reshape(shape)
            inside &= conv.reshape(rd.shape)
        r_final = np.hypot(xy[..., 0], xy[..., 1])
        valid = inside & (r_final <= (self._r_max if math.isfinite(self._r_max) else np.inf) * (1 + 1e-9))
        rays = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True), valid


def _rays_from_theta(theta, xy, rho):
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.where((rho > 0)[..., None], xy / np.where(rho > 0, rho, 1.0)[..., None], 0.0)
    st = np.sin(theta)
    return np.concatenate([q * st[..., None], np.cos(theta)[..., None]], axis=-1)


def _first_nonpositive(f, x_end: float, n: int = 4001) -> float:
    """First x in (0, x_end] where f(x) <= 0 (refined by bisection), or inf if none."""
    xs = np.linspace(0.0, x_end, n)
    with np.errstate(all="ignore"):
        v = f(xs)
    bad = ~(v > 0)
    bad[0] = False
    if not bad.any():
        return math.inf
    i = int(np.argmax(bad))
    lo, hi = xs[i - 1], xs[i]
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        with np.errstate(all="ignore"):
            ok = f(np.array(mid)) > 0
        lo, hi = (mid, hi) if ok else (lo, mid)
    return float(lo)


def _points(p) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if p.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3), got {p.shape}")
    return p


# ---------------------------------------------------------------------- converters
def omnidir_from_matlab(name: str, width: int, height: int, mapping_coefficients, stretch_matrix,
                        distortion_center, T_C_W=None) -> CameraModel:
    """A cabletrack ``omnidir`` camera from MATLAB ``fisheyeIntrinsics`` values.

    mapping_coefficients : (4,) [a0, a2, a3, a4] (a0 [px], a_k [px^(1-k)])
    stretch_matrix : (2, 2) [[c, d], [e, 1]]
    distortion_center : (2,) MATLAB's (1-based) centre [px]
    """
    a = np.asarray(mapping_coefficients, dtype=float).ravel()
    S = np.asarray(stretch_matrix, dtype=float)
    if a.size < 1 or a[0] <= 0:
        raise ValueError(f"mapping_coefficients must start with a positive a0, got {a.tolist()}")
    if S.shape != (2, 2):
        raise ValueError(f"stretch_matrix must be 2x2, got shape {S.shape}")
    a0 = a[0]
    b = [a[i] * a0 ** (i) for i in range(1, a.size)]  # a[1] is a2 -> b2 = a2 a0
    cx, cy = np.asarray(distortion_center, dtype=float) - 1.0
    K = np.array([[a0 * S[0, 0], a0 * S[0, 1], cx], [a0 * S[1, 0], a0 * S[1, 1], cy], [0, 0, 1]])
    return CameraModel(name, "omnidir", width, height, K, b, T_C_W)


def matlab_from_omnidir(cam: CameraModel) -> dict[str, np.ndarray]:
    """MATLAB ``fisheyeIntrinsics`` values (MappingCoefficients, StretchMatrix, DistortionCenter)."""
    if cam.model != "omnidir":
        raise ValueError(f"camera {cam.name!r} is {cam.model!r}, not 'omnidir'")
    K = cam.K
    a0 = K[1, 1]
    S = K[:2, :2] / a0
    a = [a0] + [bk / a0 ** (i + 1) for i, bk in enumerate(cam.dist)]
    return {"MappingCoefficients": np.array(a), "StretchMatrix": S,
            "DistortionCenter": K[:2, 2] + 1.0}


def camera_from_plant(plant_camera) -> CameraModel:
    """A CameraModel from a plant's camera entry (``cabletrack.plant.schema.Camera``)."""
    pc = plant_camera
    return CameraModel(pc.name, pc.model, pc.image_width, pc.image_height, pc.camera_matrix,
                       list(pc.distortion_coefficients), pc.T_C_W)


def cameras_from_plant(plant) -> list[CameraModel]:
    """All cameras of a plant, in the plant's order."""
    return [camera_from_plant(c) for c in plant.cameras]


# ---------------------------------------------------------------------- many cameras at once
class CameraSet:
    """Cameras projected together: points (n, 3) in W, each through its own camera ``ci`` (n,).

    The hot path of the pose solver (a frame of 8 cameras, every iteration): the parameters of all
    cameras of one model are stacked and go through ``project_intrinsics`` in one call per model.

    Parameters
    ----------
    cameras : sequence of ``CameraModel`` (immutable: a set is valid as long as its cameras).

    Attributes
    ----------
    R, t : (n_cam, 3, 3), (n_cam, 3) the cameras' T_C_W; ``centres_W`` (n_cam, 3) [m].
    """

    def __init__(self, cameras):
        self.cameras = list(cameras)
        T = np.array([np.asarray(c.T_C_W, float) for c in self.cameras]).reshape(-1, 4, 4)
        self.R, self.t = T[:, :3, :3], T[:, :3, 3]
        self.centres_W = -np.einsum("cji,cj->ci", self.R, self.t)
        self.size = np.array([[c.width, c.height] for c in self.cameras], float).reshape(-1, 2)
        self.models = np.array([c.model for c in self.cameras])
        self.n_intrinsics = np.array([c.intrinsics.size for c in self.cameras], int)
        self._groups = {}
        for model in MODELS:
            idx = np.flatnonzero(self.models == model)
            if len(idx) == 0:
                continue
            m = max(_N_LINEAR[model] + (8 if model == "pinhole" else 0),
                    max(self.cameras[i].intrinsics.size for i in idx))
            th = np.zeros((len(idx), m))
            for j, i in enumerate(idx):
                th[j, : self.cameras[i].intrinsics.size] = self.cameras[i].intrinsics
            lim = [self.cameras[i].field_limit for i in idx]
            lim = np.array([np.inf if x is None else x for x in lim])
            if model == "fisheye":
                lim = np.minimum(lim, math.pi / 2 * (1 - 1e-9))
            self._groups[model] = (idx, th, lim)
        self._single = len(self._groups) == 1
        self._cache: dict = {}
        self._pinhole = False  # pinhole_arrays(), packed on first use

    def __len__(self) -> int:
        return len(self.cameras)

    def _gather(self, ci):
        key = ci.tobytes()
        g = self._cache.get(key)
        if g is None:
            if len(self._cache) > 256:
                self._cache.clear()
            parts = []
            for model, (idx, th, lim) in self._groups.items():
                if self._single:
                    rows = slice(None)
                    loc = ci
                else:
                    local = np.full(len(self.cameras), -1)
                    local[idx] = np.arange(len(idx))
                    rows = np.flatnonzero(local[ci] >= 0)
                    loc = local[ci[rows]]
                lim_r = np.where(np.isfinite(lim), lim, 1e300)[loc]
                parts.append((model, rows, _Prepared(model, th[loc]), lim_r))
            g = (self.R[ci], self.t[ci], self.size[ci], parts)
            self._cache[key] = g
        return g

    def project(self, ci, p_W, jacobian: bool = False, within_image: bool = False, *,
                pose_jacobian: bool = False, intrinsic_jacobian: bool = False):
        """Project points through their cameras.

        Parameters
        ----------
        ci : (n,) int camera index of every point; p_W : (n, 3) points in W [m].
        jacobian : also return d(uv)/d(p_W) (n, 2, 3) [px/m].
        within_image : also mark invalid the points that land outside their image.
        pose_jacobian : also return d(uv)/d(pose) (n, 2, 6) for the left perturbation of each
            camera's T_C_W (as ``CameraModel.project``).
        intrinsic_jacobian : also return d(uv)/d(intrinsics) (n, 2, m_max), each row in its
            camera's ``intrinsic_names`` order (columns beyond its own vector are zero).

        Returns
        -------
        uv (n, 2) [px] (NaN where invalid), valid (n,) [, J_point] [, J_pose] [, J_intrinsics].
        """
        ci = np.asarray(ci, int).reshape(-1)
        p_W = np.asarray(p_W, float).reshape(-1, 3)
        R, t, s, parts = self._gather(ci)
        pC = np.einsum("nij,nj->ni", R, p_W) + t
        any_jac = jacobian or pose_jacobian or intrinsic_jacobian
        n = len(ci)
        if self._single:
            model, _, th, lim = parts[0]
            out = project_intrinsics(model, th, pC, limit=lim, jacobian=any_jac, intrinsic_jacobian=intrinsic_jacobian)
            uv, valid = out[0], out[1]
            if any_jac:
                J_C, J_t = out[2], out[3]
        else:
            uv = np.empty((n, 2))
            valid = np.zeros(n, bool)
            m_max = max(g[1].shape[1] for g in self._groups.values())
            J_C = np.empty((n, 2, 3)) if any_jac else None
            J_t = np.zeros((n, 2, m_max)) if intrinsic_jacobian else None
            for model, rows, th, lim in parts:
                if len(rows) == 0:
                    continue
                out = project_intrinsics(model, th, pC[rows], limit=lim, jacobian=any_jac,
                                         intrinsic_jacobian=intrinsic_jacobian)
                uv[rows], valid[rows] = out[0], out[1]
                if any_jac:
                    J_C[rows] = out[2]
                    if intrinsic_jacobian:
                        J_t[rows, :, : out[3].shape[2]] = out[3]
        if within_image:
            u, v = uv[:, 0], uv[:, 1]
            with np.errstate(invalid="ignore"):
                valid &= (u >= -0.5) & (u <= s[:, 0] - 0.5) & (v >= -0.5) & (v <= s[:, 1] - 0.5)
        uv[~valid] = np.nan
        if not any_jac:
            return uv, valid
        res = [uv, valid]
        if jacobian:
            Jp = J_C @ R
            Jp[~valid] = np.nan
            res.append(Jp)
        if pose_jacobian:
            Jx = np.concatenate([-(J_C @ skew(pC - t)), J_C], axis=-1)
            Jx[~valid] = np.nan
            res.append(Jx)
        if intrinsic_jacobian:
            J_t = J_t[:, :, : self.n_intrinsics.max()].copy()
            cols = np.arange(J_t.shape[2])[None, None, :] >= self.n_intrinsics[ci][:, None, None]
            J_t = np.where(cols, 0.0, J_t)
            J_t[~valid] = np.nan
            res.append(J_t)
        return tuple(res)

    def pinhole_arrays(self):
        """The set's parameters packed for the compiled pinhole kernel (``cabletrack.camera.kernels``):
        (Rc (c, 3, 3), tc (c, 3), lin (c, 5) fx fy cx cy skew [px], kd (c, 8) k1 k2 p1 p2 k3 k4 k5 k6,
        lim2 (c,) squared field limit, size (c, 2) [px]); None unless every camera is a pinhole."""
        if self._pinhole is False:
            out = None
            if self._single and "pinhole" in self._groups:
                _, th, lim = self._groups["pinhole"]
                kd = np.zeros((len(th), 8))
                kd[:, : th.shape[1] - 5] = th[:, 5:13]
                lim2 = np.where(np.isfinite(lim), np.asarray(lim, float) ** 2, np.inf)
                out = (np.ascontiguousarray(self.R), np.ascontiguousarray(self.t), np.ascontiguousarray(th[:, :5]),
                       kd, lim2, np.ascontiguousarray(self.size))
            self._pinhole = out
        return self._pinhole


_SETS: dict = {}


def camera_set(cameras) -> CameraSet:
    """A cached ``CameraSet`` for this list of (immutable) camera objects."""
    key = tuple(map(id, cameras))
    cs = _SETS.get(key)
    if cs is None or not all(map(operator.is_, cs.cameras, cameras)):
        if len(_SETS) > 64:
            _SETS.clear()
        cs = CameraSet(cameras)
        _SETS[key] = cs
    return cs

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

Jacobians: ``J_point`` is d(u, v)/d(p_W) (..., 2, 3) [px/m]; ``J_pose`` is d(u, v)/d(dr, dt)
(..., 2, 6) for the left perturbation of T_C_W, ``R_C_W = exp([dr]x) R_hat``, ``t_C_W = t_hat + dt``
(docs/conventions.md), in [px/rad] and [px/m].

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


def _safe_monotone_solve(f, df, target, lo, hi, x0, tol=1e-15, iters=_NEWTON_ITERS):
    """Solve f(x) = target for increasing f on [lo, hi], elementwise (Newton with bisection safeguard).

    Works on the not-yet-converged elements only. Returns (x, converged); ``target`` must lie in
    [f(lo), f(hi)] for convergence.
    """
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
        fx = f(xa) - t[act]
        done = np.abs(fx) <= thr[act]
        la = np.where(fx < 0, xa, lo[act])
        ha = np.where(fx > 0, xa, hi[act])
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = xa - fx / df(xa)
        bad = ~np.isfinite(xn) | (xn <= la) | (xn >= ha)
        xn = np.where(bad, 0.5 * (la + ha), xn)
        x[act] = np.where(done, xa, xn)
        lo[act], hi[act] = la, ha
        act = act[~done]
    with np.errstate(invalid="ignore"):
        ok = np.abs(f(x) - t) <= 1e-12 * np.maximum(1.0, np.abs(t))
    return x.reshape(shape), ok.reshape(shape)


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
    def project(self, p_W, jacobians: bool = False, *, within_image: bool = False):
        """Project world points.

        Parameters
        ----------
        p_W : (..., 3) points in W [m]
        jacobians : also return d(uv)/d(p_W) (..., 2, 3) [px/m] and d(uv)/d(pose) (..., 2, 6)
            over the left perturbation (rotation vector [rad], translation [m]) of T_C_W.
        within_image : also mark invalid the points that land outside the image.

        Returns
        -------
        uv (..., 2) [px], valid (..., ) bool [, J_point (..., 2, 3), J_pose (..., 2, 6)]
        """
        p_W = _points(p_W)
        R, t = self._T[:3, :3], self._T[:3, 3]
        p_C = p_W @ R.T + t
        if not jacobians:
            uv, valid = self.project_camera(p_C, within_image=within_image)
            return uv, valid
        uv, valid, J = self.project_camera(p_C, jacobian=True, within_image=within_image)
        J_point = J @ R
        # d p_C / d dr = -[R p_W]x ; d p_C / d dt = I
        Rp = p_C - t
        J_pose = np.concatenate([-(J @ skew(Rp)), J], axis=-1)
        return uv, valid, J_point, J_pose

    def project_camera(self, p_C, jacobian: bool = False, *, within_image: bool = False):
        """Project points given in the camera frame C.

        p_C : (..., 3) [m]. Returns uv (..., 2) [px], valid (...,) bool[, J (..., 2, 3) [px/m]].
        """
        p_C = _points(p_C)
        if self.model == "pinhole":
            xy_d, valid, Jd = self._pinhole_distort(p_C, jacobian)
        else:
            xy_d, valid, Jd = self._radial_distort(p_C, jacobian)
        uv = xy_d @ self._A.T + self._c
        if within_image:
            valid = valid & self.in_image(uv)
        uv = np.where(valid[..., None], uv, np.nan)
        if not jacobian:
            return uv, valid
        J = np.einsum("ij,...jk->...ik", self._A, Jd)
        J = np.where(valid[..., None, None], J, np.nan)
        return uv, valid, J

    def in_image(self, uv, margin_px: float = 0.0) -> np.ndarray:
        """Whether pixels (..., 2) lie inside the image, ``margin_px`` from its border. Returns (...,) bool."""
        uv = np.asarray(uv, dtype=float)
        with np.errstate(invalid="ignore"):
            return ((uv[..., 0] >= -0.5 + margin_px) & (uv[..., 0] <= self.width - 0.5 - margin_px)
                    & (uv[..., 1] >= -0.5 + margin_px) & (uv[..., 1] <= self.height - 0.5 - margin_px))

    def _pinhole_distort(self, p, jac):
        X, Y, Z = p[..., 0], p[..., 1], p[..., 2]
        finite = np.all(np.isfinite(p), axis=-1)
        front = finite & (Z > 0)
        Zs = np.where(front, Z, 1.0)
        x, y = np.where(front, X, 0.0) / Zs, np.where(front, Y, 0.0) / Zs
        r2 = x * x + y * y
        valid = front & (r2 <= self._r_max ** 2)
        k = self._k
        p1, p2 = k[2], k[3]
        n, m = _poly(self._num, r2), _poly(self._den, r2)
        rad = n / m
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        xy_d = np.stack([xd, yd], axis=-1)
        if not jac:
            return xy_d, valid, None
        drad = (_poly(_dpoly(self._num), r2) * m - n * _poly(_dpoly(self._den), r2)) / (m * m)  # d rad / d r2
        D = np.empty(x.shape + (2, 2))
        D[..., 0, 0] = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        D[..., 0, 1] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        D[..., 1, 0] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        D[..., 1, 1] = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        P = np.zeros(x.shape + (2, 3))
        P[..., 0, 0] = 1 / Zs
        P[..., 1, 1] = 1 / Zs
        P[..., 0, 2] = -x / Zs
        P[..., 1, 2] = -y / Zs
        return xy_d, valid, D @ P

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

    def _rho_of_theta(self, theta):
        """Normalised image radius rho(theta) and d rho / d theta for the radial models."""
        if self.model == "fisheye":
            return self._kb_thetad(theta), self._kb_dthetad(theta)
        x0 = theta  # the model is the pinhole near the axis; bisection safeguards the rest
        rho, _ = _safe_monotone_solve(self._om_theta, self._om_dtheta, theta, 0.0, self._rho_max,
                                      np.minimum(np.tan(np.minimum(x0, 1.2)), self._rho_max))
        return rho, 1.0 / self._om_dtheta(rho)

    def _radial_distort(self, p, jac):
        X, Y, Z = p[..., 0], p[..., 1], p[..., 2]
        finite = np.all(np.isfinite(p), axis=-1)
        Xs, Ys, Zs = (np.where(finite, a, 0.0) for a in (X, Y, Z))
        r = np.hypot(Xs, Ys)
        norm = np.hypot(r, Zs)
        theta = np.arctan2(r, Zs)
        valid = finite & (norm > 0) & (theta <= self._theta_max)
        theta_c = np.where(valid, theta, 0.0)
        rho, drho = self._rho_of_theta(theta_c)
        on_axis = r == 0
        rs = np.where(on_axis, 1.0, r)
        Zpos = np.where(valid & on_axis, Zs, 1.0)
        # rho / r, with its limit drho(0) / Z on the optical axis
        s = np.where(on_axis, drho / Zpos, rho / rs)
        xy_d = s[..., None] * np.stack([Xs, Ys], axis=-1)
        if not jac:
            return xy_d, valid, None
        q = np.stack([np.where(on_axis, 1.0, Xs / rs), np.where(on_axis, 0.0, Ys / rs)], axis=-1)
        n2 = np.where(norm > 0, norm * norm, 1.0)
        a = drho * Zs / n2  # coefficient of q q^T
        qqT = q[..., :, None] * q[..., None, :]
        J = np.zeros(theta.shape + (2, 3))
        J[..., :, :2] = a[..., None, None] * qqT + s[..., None, None] * (np.eye(2) - qqT)
        J[..., :, 2] = -q * (drho * r / n2)[..., None]
        return xy_d, valid, J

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
            f, _, _ = self._pinhole_distort(pc, False)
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

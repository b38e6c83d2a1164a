"""Rigid transforms and rotations, on scipy's Rotation.

Conventions (docs/conventions.md): a pose ``T_a_b`` maps coordinates in frame b to frame a,
``p_a = R_a_b @ p_b + t_a_b``. Poses are stored as 4x4 homogeneous matrices of shape (..., 4, 4)
so that they broadcast over arrays of poses; rotation vectors are axis * angle [rad].
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation


def _as_array(x, last: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape[-1:] != (last,):
        raise ValueError(f"{name} must have shape (..., {last}), got {a.shape}")
    return a


def cross(a, b) -> np.ndarray:
    """Cross products of (..., 3) arrays, broadcast like ``np.cross`` but without its axis handling:
    about 5x faster for the small arrays of the statics and kinematics loops."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.size == 3 and b.size == 3 and a.shape[-1:] == b.shape[-1:] == (3,):
        # one pair (the statics' point loads): the same products in floats, a third of the time
        (a0, a1, a2), (b0, b1, b2) = a.reshape(3).tolist(), b.reshape(3).tolist()
        return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)).reshape(
            a.shape if a.ndim >= b.ndim else b.shape)  # leading dimensions all 1: the longer shape
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def T_from_Rt(R, t) -> np.ndarray:
    """Homogeneous transform from rotation matrices (..., 3, 3) and translations (..., 3) [m]."""
    R = np.asarray(R, dtype=float)
    t = _as_array(t, 3, "t")
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (..., 3, 3), got {R.shape}")
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def Rt_from_T(T) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (..., 3, 3) and translation (..., 3) of homogeneous transforms (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"T must have shape (..., 4, 4), got {T.shape}")
    return T[..., :3, :3], T[..., :3, 3]


_SMALL_ANGLE = 1e-6


def R_from_rvec(rvec) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from rotation vectors (..., 3) [rad]: Rodrigues' formula, the
    exponential map of SO(3) (``cabletrack.geometry.exp_so3`` is this function).

    ``R = I + sin(th)/th K + (1 - cos(th))/th^2 K^2`` with ``K = [rvec]x``, ``th = |rvec|``
    (T. D. Barfoot, "State Estimation for Robotics", 2017, Eq. 7.11); the series below 1e-6 rad
    (truncation error below 1e-24).
    """
    w = np.asarray(rvec, dtype=float)
    if w.shape == (3,):  # the pose solver's hot path: one vector, scalar maths
        th = math.sqrt(float(w @ w))
        K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        if th < _SMALL_ANGLE:
            return np.eye(3) + K + 0.5 * K @ K
        return np.eye(3) + math.sin(th) / th * K + (1.0 - math.cos(th)) / th**2 * K @ K
    w = _as_array(w, 3, "rvec")
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = th < _SMALL_ANGLE
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a * K + b * (K @ K)


def rvec_from_R(R) -> np.ndarray:
    """Rotation vectors (..., 3) [rad] from rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    flat = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec()
    return flat.reshape(R.shape[:-2] + (3,))


def quat_xyzw_from_R(R) -> np.ndarray:
    """Unit quaternions (..., 4) in scalar-last order (x, y, z, w) from rotation matrices."""
    R = np.asarray(R, dtype=float)
    flat = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    return flat.reshape(R.shape[:-2] + (4,))


def R_from_quat_xyzw(q) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from quaternions (..., 4) in scalar-last order."""
    q = _as_array(q, 4, "quaternion")
    flat = Rotation.from_quat(q.reshape(-1, 4)).as_matrix()
    return flat.reshape(q.shape[:-1] + (3, 3))


def T_from_rvec_tvec(rvec, tvec) -> np.ndarray:
    """Homogeneous transform from a rotation vector [rad] and a translation [m] (OpenCV's pair)."""
    return T_from_Rt(R_from_rvec(rvec), tvec)


def rvec_tvec_from_T(T) -> tuple[np.ndarray, np.ndarray]:
    """Rotation vector [rad] and translation [m] of a homogeneous transform."""
    R, t = Rt_from_T(T)
    return rvec_from_R(R), t.copy()


def invert(T) -> np.ndarray:
    """Inverse of rigid transforms: ``T_b_a`` from ``T_a_b``, shape (..., 4, 4)."""
    R, t = Rt_from_T(T)
    Rt = np.swapaxes(R, -1, -2)
    return T_from_Rt(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def compose(*Ts) -> np.ndarray:
    """Product ``T_a_b @ T_b_c @ ...``; broadcasts over leading dimensions."""
    out = np.asarray(Ts[0], dtype=float)
    for T in Ts[1:]:
        out = out @ np.asarray(T, dtype=float)
    return out


def transform_points(T, p) -> np.ndarray:
    """Apply ``T_a_b`` (..., 4, 4) to points ``p_b`` (..., 3) [m]; returns ``p_a`` (..., 3)."""
    R, t = Rt_from_T(T)
    p = _as_array(p, 3, "points")
    return np.einsum("...ij,...j->...i", R, p) + t


def rotate_vectors(T_or_R, v) -> np.ndarray:
    """Rotate direction vectors (..., 3) by the rotation of a transform (4x4) or a rotation (3x3)."""
    M = np.asarray(T_or_R, dtype=float)
    R = M[..., :3, :3]
    return np.einsum("...ij,...j->...i", R, _as_array(v, 3, "vectors"))


def skew(v) -> np.ndarray:
    """Skew-symmetric matrices (..., 3, 3) with ``skew(a) @ b == cross(a, b)``."""
    v = _as_array(v, 3, "v")
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def rotation_between(a, b) -> np.ndarray:
    """The smallest rotation (..., 3, 3) that turns unit vector ``a`` into unit vector ``b``.

    Antiparallel vectors have no unique smallest rotation; a half turn about an axis
    perpendicular to ``a`` is returned.
    """
    a = _as_array(a, 3, "a")
    b = _as_array(b, 3, "b")
    a, b = np.broadcast_arrays(a / np.linalg.norm(a, axis=-1, keepdims=True),
                               b / np.linalg.norm(b, axis=-1, keepdims=True))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.einsum("...i,...i->...", a, b)
    angle = np.arctan2(s, c)
    # Antiparallel: any axis perpendicular to a.
    anti = s < 1e-12
    if np.any(anti):
        helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        perp = np.cross(a, helper)
        axis = np.where(anti[..., None], perp, axis)
        s = np.where(anti, np.linalg.norm(axis, axis=-1), s)
    unit = axis / np.where(s > 0, s, 1.0)[..., None]
    return R_from_rvec(unit * angle[..., None])


def axis_angle_error(a, b) -> np.ndarray:
    """Angle [rad] between unit vectors (..., 3), robust near 0 and pi."""
    a = _as_array(a, 3, "a")
    b = _as_array(b, 3, "b")
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.einsum("...i,...i->...", a, b))

"""SO(3) helpers: the exponential (Rodrigues), its inverse, and the left Jacobian.

Rotation vectors ``w`` [rad] (axis times angle); the left perturbation of docs/conventions.md,
``R = exp([dr]x) R_hat``. The left Jacobian relates an increment of the rotation vector to that
perturbation: ``exp(w + d) = exp([J_l(w) d]x) exp(w)`` to first order.

References
----------
[1] T. D. Barfoot, "State Estimation for Robotics", Cambridge University Press, 2017,
    Eq. 7.11 (exponential map), Eq. 7.77a (left Jacobian).
"""

from __future__ import annotations


import numpy as np

from cabletrack.geometry.transforms import R_from_rvec, rvec_from_R, skew

__all__ = ["exp_so3", "log_so3", "left_jacobian_so3"]

_SMALL = 1e-6  # below it, series (truncation error below 1e-24)


# The exponential map is Rodrigues' formula: one implementation, under both names.
exp_so3 = R_from_rvec


def log_so3(R) -> np.ndarray:
    """Rotation vectors (..., 3) [rad], angle in [0, pi], of rotation matrices (..., 3, 3)."""
    return rvec_from_R(R)


def left_jacobian_so3(w) -> np.ndarray:
    """Left Jacobian of SO(3), (..., 3, 3), of rotation vectors w (..., 3) [rad] ([1], Eq. 7.77a).

    ``exp(w + d) = exp([J_l(w) d]x) exp(w)`` to first order; series below 1e-6 rad.
    """
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    S = skew(w)
    small = th < _SMALL
    ths = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(ths)) / ths**2)
    b = np.where(small, 1.0 / 6 - th**2 / 120, (ths - np.sin(ths)) / ths**3)
    return np.eye(3) + a * S + b * (S @ S)

"""Rigid transforms and rotations (frames and notation: docs/conventions.md)."""

from .transforms import (
    R_from_quat_xyzw,
    R_from_rvec,
    Rt_from_T,
    T_from_Rt,
    T_from_rvec_tvec,
    axis_angle_error,
    compose,
    cross,
    invert,
    quat_xyzw_from_R,
    rotate_vectors,
    rotation_between,
    rvec_from_R,
    rvec_tvec_from_T,
    skew,
    transform_points,
)
from .robust import LOSSES, robust_loss
from .so3 import exp_so3, left_jacobian_so3, log_so3

__all__ = [
    "R_from_quat_xyzw", "R_from_rvec", "Rt_from_T", "T_from_Rt", "T_from_rvec_tvec",
    "axis_angle_error", "compose", "cross", "invert", "quat_xyzw_from_R", "rotate_vectors",
    "rotation_between", "rvec_from_R", "rvec_tvec_from_T", "skew", "transform_points",
    "exp_so3", "log_so3", "left_jacobian_so3", "LOSSES", "robust_loss",
]

from .alignment import kabsch, umeyama  # noqa: E402

__all__ += ["kabsch", "umeyama"]

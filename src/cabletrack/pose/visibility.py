"""Which LEDs a camera sees at a receiver pose: the rule the pose measurement predicts with.

An LED is seen by a camera when it is in front of the camera, projects inside the image, the
camera lies within the LED's emission half angle, and the segment from the LED to the camera's
centre does not cross the receiver's cylindrical body (a ray-cylinder test, caps included).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from cabletrack.pose._project import projector_for
from cabletrack.pose.layout import LedLayout


def segment_hits_cylinder(a, b, radius: float, half_length: float, eps: float = 1e-9) -> np.ndarray:
    """Whether segments from ``a`` to ``b`` (..., 3) cross a solid cylinder (axis z, centred at 0).

    The cylinder is x^2 + y^2 <= radius^2, |z| <= half_length [m]; endpoints touching it do not count.
    Returns (...,) bool.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = b - a
    # Clip the segment parameter range to the slab |z| <= h.
    dz = d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half_length - a[..., 2]) / dz
        t2 = (half_length - a[..., 2]) / dz
    inside_slab = np.abs(a[..., 2]) <= half_length
    tz_lo = np.where(np.abs(dz) > 1e-15, np.minimum(t1, t2), np.where(inside_slab, -np.inf, np.inf))
    tz_hi = np.where(np.abs(dz) > 1e-15, np.maximum(t1, t2), np.where(inside_slab, np.inf, -np.inf))
    # Infinite cylinder: |a_xy + t d_xy|^2 <= r^2.
    A = d[..., 0] ** 2 + d[..., 1] ** 2
    B = 2 * (a[..., 0] * d[..., 0] + a[..., 1] * d[..., 1])
    C = a[..., 0] ** 2 + a[..., 1] ** 2 - radius**2
    disc = B * B - 4 * A * C
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        tc_lo = np.where(A > 1e-15, (-B - sq) / (2 * A), np.where(C <= 0, -np.inf, np.inf))
        tc_hi = np.where(A > 1e-15, (-B + sq) / (2 * A), np.where(C <= 0, np.inf, -np.inf))
    tc_lo = np.where((A > 1e-15) & (disc < 0), np.inf, tc_lo)
    tc_hi = np.where((A > 1e-15) & (disc < 0), -np.inf, tc_hi)
    lo = np.maximum.reduce([tz_lo, tc_lo, np.full_like(A, eps)])
    hi = np.minimum.reduce([tz_hi, tc_hi, np.full_like(A, 1 - eps)])
    return lo < hi


def visible_leds(cameras: Sequence, layout: LedLayout, T_W_R, *, occlusion: bool = True,
                 centres_W: np.ndarray | None = None):
    """Which LEDs each camera sees at a receiver pose, and where.

    Parameters
    ----------
    cameras : sequence of CameraModel (c of them).
    layout : the LEDs and the body.
    T_W_R : (4, 4) receiver pose.

    Returns
    -------
    uv (c, m, 2) [px] (NaN where not projectable), visible (c, m) bool.
    """
    T = np.asarray(T_W_R, float)
    R, t = T[:3, :3], T[:3, 3]
    P = layout.positions_m
    pW = P @ R.T + t
    centres = projector_for(cameras).centres if centres_W is None else centres_W
    c_R = (centres - t) @ R                               # camera centres in R (c, 3)
    to_cam = c_R[:, None, :] - P[None, :, :]              # (c, m, 3)
    dist = np.linalg.norm(to_cam, axis=-1)
    cosang = np.einsum("cmk,mk->cm", to_cam, layout.directions) / np.maximum(dist, 1e-12)
    emit = cosang >= np.cos(layout.half_angle_rad)[None, :]
    if occlusion and layout.body_radius_m > 0:
        hit = segment_hits_cylinder(np.broadcast_to(P[None], to_cam.shape),
                                    np.broadcast_to(c_R[:, None, :], to_cam.shape),
                                    layout.body_radius_m, layout.body_half_length_m)
        emit &= ~hit
    nc, m = len(cameras), len(P)
    ci = np.repeat(np.arange(nc), m)
    u, v = projector_for(cameras).project(ci, np.tile(pW, (nc, 1)), within_image=True)
    uv = u.reshape(nc, m, 2)
    vis = v.reshape(nc, m) & emit
    return uv, vis

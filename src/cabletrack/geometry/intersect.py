"""Intersections of segments with solids (the sight-line tests of LED visibility).

A segment meets a solid when the range of its parameter inside the solid is not empty: the
slab-clipping method of ray tracing (the parameter range is the intersection of the ranges inside
each bounding surface), e.g. [1] sec. 16.3 on ray-object intersections.

References
----------
[1] T. Akenine-Moller, E. Haines, N. Hoffman, "Real-Time Rendering", 3rd ed., A K Peters, 2008.
"""

from __future__ import annotations

import numpy as np

_TINY = 1e-15


def segment_hits_cylinder(a, b, radius: float, half_length: float, eps: float = 1e-9) -> np.ndarray:
    """Whether segments from ``a`` to ``b`` (..., 3) cross a solid cylinder (axis z, centred at 0).

    The cylinder is x^2 + y^2 <= radius^2, |z| <= half_length [m], end caps included. Only the open
    part ``eps < t < 1 - eps`` of the segment ``a + t (b - a)`` counts [1]: endpoints on the surface
    (an LED on the body) do not hit it, nor does a segment that only touches it (tangent).
    Returns (...,) bool.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    a, b = np.broadcast_arrays(a, b)
    d = b - a
    # The parameter range inside the slab |z| <= h (all or nothing for a segment parallel to it).
    dz = d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half_length - a[..., 2]) / dz
        t2 = (half_length - a[..., 2]) / dz
    inside_slab = np.abs(a[..., 2]) <= half_length
    tz_lo = np.where(np.abs(dz) > _TINY, np.minimum(t1, t2), np.where(inside_slab, -np.inf, np.inf))
    tz_hi = np.where(np.abs(dz) > _TINY, np.maximum(t1, t2), np.where(inside_slab, np.inf, -np.inf))
    # ... inside the infinite cylinder: |a_xy + t d_xy|^2 <= r^2, a quadratic A t^2 + B t + C <= 0.
    A = d[..., 0] ** 2 + d[..., 1] ** 2
    B = 2 * (a[..., 0] * d[..., 0] + a[..., 1] * d[..., 1])
    C = a[..., 0] ** 2 + a[..., 1] ** 2 - radius**2
    disc = B * B - 4 * A * C
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        tc_lo = np.where(A > _TINY, (-B - sq) / (2 * A), np.where(C <= 0, -np.inf, np.inf))
        tc_hi = np.where(A > _TINY, (-B + sq) / (2 * A), np.where(C <= 0, np.inf, -np.inf))
    tc_lo = np.where((A > _TINY) & (disc < 0), np.inf, tc_lo)
    tc_hi = np.where((A > _TINY) & (disc < 0), -np.inf, tc_hi)
    lo = np.maximum.reduce([tz_lo, tc_lo, np.full_like(A, eps)])
    hi = np.minimum.reduce([tz_hi, tc_hi, np.full_like(A, 1 - eps)])
    return lo < hi

"""Which LEDs each camera should see at a receiver pose, and where: the pose measurement's prediction.

The rule is ``cabletrack.camera.visibility`` (the LED's cone, the receiver's body, the camera's
field and image), with the LED's half-intensity cone; the same rule makes the simulated
observations (``cabletrack.sim.observations``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from cabletrack.camera.visibility import emitter_visibility
from cabletrack.camera.models import camera_set
from cabletrack.pose.layout import LedLayout


def visible_leds(cameras: Sequence, layout: LedLayout, T_W_R, *, occlusion: bool = True,
                 centres_W: np.ndarray | None = None):
    """Which LEDs each camera sees at a receiver pose, and where.

    Parameters
    ----------
    cameras : sequence of CameraModel (c of them).
    layout : the LEDs and the body.
    T_W_R : (4, 4) receiver pose.
    occlusion : False leaves the body out (the cone and the image only).
    centres_W : (c, 3) the cameras' centres in W [m], if the caller has them.

    Returns
    -------
    uv (c, m, 2) [px] (NaN where not projectable), visible (c, m) bool.
    """
    T = np.asarray(T_W_R, float)
    R, t = T[:3, :3], T[:3, 3]
    P = layout.positions_m
    fast = predict_compiled(cameras, layout, T, occlusion=occlusion, centres_W=centres_W)
    if fast is not None:
        return fast
    pW = P @ R.T + t
    centres = camera_set(cameras).centres_W if centres_W is None else centres_W
    c_R = (centres - t) @ R                               # camera centres in R (c, 3)
    seen = emitter_visibility(c_R[:, None, :], P[None, :, :], layout.directions[None, :, :],
                              np.cos(layout.half_angle_rad)[None, :],
                              body_radius_m=layout.body_radius_m if occlusion else 0.0,
                              body_half_length_m=layout.body_half_length_m)
    nc, m = len(cameras), len(P)
    ci = np.repeat(np.arange(nc), m)
    u, v = camera_set(cameras).project(ci, np.tile(pW, (nc, 1)), within_image=True)
    uv = u.reshape(nc, m, 2)
    vis = v.reshape(nc, m) & seen.visible
    return uv, vis


def predict_compiled(cameras: Sequence, layout: LedLayout, T_W_R, *, occlusion: bool = True,
                     cone_margin_rad: float = 0.0, centres_W=None):
    """``visible_leds`` by the compiled kernel (``pose.kernels.predict_leds``), the cones widened
    by ``cone_margin_rad``; None when the cameras are not all pinholes (then the numpy rule)."""
    args = compiled_inputs(cameras, layout, occlusion=occlusion, cone_margin_rad=cone_margin_rad, centres_W=centres_W)
    if args is None:
        return None
    from cabletrack.pose.kernels import predict_leds

    T = np.asarray(T_W_R, float)
    return predict_leds(*args, np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def compiled_inputs(cameras: Sequence, layout: LedLayout, *, occlusion: bool = True, cone_margin_rad: float = 0.0,
                    centres_W=None):
    """The leading arguments of the compiled prediction (``pose.kernels.predict_leds`` and the
    kernels built on it): the cameras' pinhole arrays, their centres, the LEDs' positions,
    directions, cosines of the (widened) cones, the body's radius (0 without ``occlusion``) and
    half length; None unless every camera is a pinhole. Cached on the layout (the tracker calls
    this three times a frame; layouts and cameras are not modified in place)."""
    cs = camera_set(cameras)
    pin = cs.pinhole_arrays()
    if pin is None:
        return None
    own = centres_W is None or centres_W is cs.centres_W
    key = (id(cs), bool(occlusion), float(cone_margin_rad), float(layout.body_radius_m), float(layout.body_half_length_m))
    cache = layout.__dict__.setdefault("_compiled_inputs", {})
    hit = cache.get(key) if own else None
    if hit is not None and all(a is b for a, b in zip(hit, (cs, layout.positions_m, layout.directions,
                                                             layout.half_angle_rad))):
        return hit[4]
    centres = cs.centres_W if centres_W is None else np.ascontiguousarray(centres_W, dtype=float)
    args = (*pin, centres, np.ascontiguousarray(layout.positions_m, dtype=float),
            np.ascontiguousarray(layout.directions, dtype=float),
            np.ascontiguousarray(np.cos(layout.half_angle_rad + cone_margin_rad), dtype=float),
            float(layout.body_radius_m) if occlusion else 0.0, float(layout.body_half_length_m))
    if own:
        if len(cache) > 16:
            cache.clear()
        cache[key] = (cs, layout.positions_m, layout.directions, layout.half_angle_rad, args)
    return args

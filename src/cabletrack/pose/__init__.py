"""LED identification and multi-camera 6-DOF pose estimation with covariance (DESIGN.md, `pose`).

Main entry points:

- ``estimate_pose(cameras, led_positions_R, observations, prior=None, ...) -> (PoseResult, info)``:
  identify (tracking from ``prior`` or cold start) and solve, over any subset of cameras.
- ``observations_from_images(cameras, images)``: detect the blobs of one frame per camera.
- ``visible_leds(cameras, layout, T_W_R)``: which LEDs each camera should see, and where.
- ``solve_pose`` (identified observations -> pose), ``crb_covariance``, ``pose_error``, ``nees``.

pose is measurement only: simulated observations and accuracy studies are in ``cabletrack.sim``
(``sim.observations.simulate_observations``, ``sim.accuracy.accuracy_study``).
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from cabletrack.exchange.observations import Observations
from cabletrack.pose.association import associate, track
from cabletrack.pose.blobs import Blobs, blobs_from_observations
from cabletrack.pose.cold_start import cold_start
from cabletrack.pose.layout import LedLayout, as_layout, observations_from_images
from cabletrack.pose.solve import PoseResult, SolveInfo, crb_covariance, nees, pose_error, solve_pose
from cabletrack.pose.symmetry import symmetry_rotations
from cabletrack.pose.visibility import visible_leds

__all__ = ["estimate_pose", "PoseResult", "SolveInfo", "LedLayout", "Observations", "observations_from_images",
           "visible_leds", "solve_pose", "crb_covariance", "pose_error", "nees",
           "associate", "track", "cold_start", "symmetry_rotations", "blobs_from_observations", "Blobs",
           "as_layout"]


def estimate_pose(cameras: Sequence, led_positions_R, observations: Observations, prior=None, *,
                  layout: LedLayout | None = None, sigma_px: float = 0.5, gate_px: float = 20.0,
                  cold_start_on_failure: bool = True, spin_reference=None,
                  **solve_kwargs) -> tuple[PoseResult, dict]:
    """The receiver's pose from one frame of unidentified blobs.

    Parameters
    ----------
    cameras : sequence of ``cabletrack.camera.CameraModel``; observation keys are their names.
    led_positions_R : (m, 3) LED positions in R [m] (ignored when ``layout`` is given).
    observations : ``Observations`` of one frame (per camera name, (k, 2) blobs [px]); their ids,
        where given, name LEDs of ``layout`` (without a layout, ``"0"`` .. the rows of ``led_positions_R``).
    prior : (4, 4) predicted pose T_W_R for tracking, or None for a cold start.
    layout : the LEDs' directions, cones and the occluding body (a ``LedLayout`` or the plant);
        without it every LED is taken as visible from everywhere (no occlusion).
    sigma_px : centroid sigma [px] for blobs that carry none.
    gate_px : tracking gate around each predicted LED [px].
    cold_start_on_failure : if tracking gives no valid pose, retry with a cold start.
    spin_reference : rough R_W_R (3, 3) to pick among symmetric equivalents in a cold start
        (default: the prior's rotation when there is one).
    solve_kwargs : passed to ``solve_pose`` (loss, loss_scale, alpha, max_condition, ...).

    Returns
    -------
    (PoseResult, info): ``info`` holds "mode" ("tracking" / "cold start"), "iterations", "cost",
    "stop", "assigned", "ambiguous", "rejected_blobs", "time_s" and, after a cold start,
    "hypotheses", "symmetry_order", "spin_ambiguity_rad".
    """
    t0 = time.perf_counter()
    if layout is not None:
        layout = as_layout(layout)
    if layout is None:
        P = np.asarray(led_positions_R, float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) < 4:
            raise ValueError(f"led_positions_R must have shape (m >= 4, 3), got {P.shape}")
        layout = LedLayout(P, np.zeros_like(P), np.full(len(P), np.pi), np.arange(len(P)))
        # Direction zero and a half angle of pi: cos(angle) >= -1 always holds, so all are visible.
    blobs = blobs_from_observations(cameras, observations, sigma_px, layout)
    info = {"rejected_blobs": blobs.rejected, "blobs": int(len(blobs.uv))}
    known = blobs.ids >= 0
    if prior is not None:
        prior = np.asarray(prior, float)
        if prior.shape != (4, 4) or not np.all(np.isfinite(prior)):
            raise ValueError(f"prior must be a finite (4, 4) pose, got shape {prior.shape}")
    if len(blobs.uv) and known.all() and prior is not None:
        res, si = solve_pose(cameras, layout.positions_m, blobs.camera_index, blobs.ids, blobs.uv,
                             blobs.sigma_px, prior, **solve_kwargs)
        info["mode"] = "known ids"
    elif len(blobs.uv) == 0:
        res, si = PoseResult.invalid("too few LEDs: empty frame (no usable blobs)"), SolveInfo(stop="empty frame")
        info["mode"] = "none"
    else:
        res = None
        if prior is not None:
            res, si = track(cameras, layout, blobs, prior, gate_px=gate_px, **solve_kwargs)
            st = si.extra
            info.update(st)
            info["mode"] = "tracking"
        if res is None or (not res.valid and cold_start_on_failure):
            ref = spin_reference if spin_reference is not None else (None if prior is None else prior[:3, :3])
            res2, si2 = cold_start(cameras, layout, blobs, spin_reference=ref, **solve_kwargs)
            st2 = si2.extra
            if res is None or res2.valid or not np.all(np.isfinite(res.T_W_R)):
                res, si = res2, si2
                info.update(st2)
                info["mode"] = "cold start"
    info.update({"iterations": si.iterations, "cost": si.cost, "stop": si.stop, "outliers": si.outliers,
                 "condition": si.condition, "time_s": time.perf_counter() - t0})
    if not res.valid and blobs.rejected and res.reason:
        res.reason += f" (rejected blobs: {blobs.rejected})"
    return res, info

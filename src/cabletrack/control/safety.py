"""The safe set of the receiver and how a command is kept inside it.

A pose is safe when the receiver's centre is inside the plant's workspace box and the nominal model
finds cable tensions within [tension_min, tension_max] that balance the loads (with cable lengths within
the drums' range). A target outside the safe set is replaced by the nearest safe pose on the straight
path (position lerp, rotation slerp) from the last safe command toward it, found by bisection; the
controller logs that as an event. Stow pose: the receiver's centre at ``receiver.stow_position_m`` with
its axis vertical.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from cabletrack.cdpr.model import RobotModel

LENGTH_REASONS = ("a cable is shorter than length_min", "a cable is longer than length_max")


@dataclass(frozen=True)
class SafetyCheck:
    """safe: bool; reason: '' when safe; tensions_n (n,) [N] and lengths_m (n,) [m] from the nominal IK."""

    safe: bool
    reason: str
    tensions_n: np.ndarray
    lengths_m: np.ndarray


def stow_pose(plant) -> np.ndarray:
    """(4, 4) stow pose: centre at receiver.stow_position_m, axis vertical, no spin."""
    T = np.eye(4)
    T[:3, 3] = plant.receiver.stow_position_m
    return T


def check_pose(model: RobotModel, T_W_R, force_W, *, check_lengths: bool = True) -> SafetyCheck:
    """Whether a pose (4, 4) is in the safe set of the nominal model (workspace, tensions, lengths)
    under the plant's loads plus force_W (3,) [N] at the receiver's centre; check_lengths False
    leaves the drums' length range out (the pose stays safe when only lengths are out of range)."""
    ws = model.plant.workspace
    ik = model.ik(T_W_R, force_W)
    t, L = ik.tensions, ik.unstretched_lengths
    p = T_W_R[:3, 3]
    if not ws.contains(p):
        return SafetyCheck(False, f"centre {np.round(p, 3).tolist()} m outside the workspace "
                                  f"{list(ws.min_m)}..{list(ws.max_m)} m", t, L)
    if not bool(ik.feasible):
        reason = str(ik.reason)
        lengths_only = all(part.split(":")[0] in LENGTH_REASONS for part in reason.split("; "))
        if check_lengths or not lengths_only:
            return SafetyCheck(False, reason, t, L)
    return SafetyCheck(True, "", t, L)


def interpolate_pose(T_a, T_b, s: float) -> np.ndarray:
    """Pose a fraction s in [0, 1] of the way from T_a to T_b (position lerp, rotation slerp)."""
    rots = Rotation.from_matrix(np.stack([T_a[:3, :3], T_b[:3, :3]]))
    T = np.eye(4)
    T[:3, :3] = Slerp([0.0, 1.0], rots)([s]).as_matrix()[0]
    T[:3, 3] = (1 - s) * T_a[:3, 3] + s * T_b[:3, 3]
    return T


def clamp_to_safe(model: RobotModel, T_safe, T_target, force_W, *, iterations: int = 12,
                  check_lengths: bool = True):
    """The farthest safe pose on the path from a safe pose toward a target, by bisection.

    Returns (T (4, 4), fraction s in [0, 1] of the path kept, SafetyCheck of the target). s = 1 when the
    target itself is safe. The path is assumed to leave the safe set once (the set is locally convex
    along it); the bisection keeps the last safe point it found.
    """
    target = check_pose(model, T_target, force_W, check_lengths=check_lengths)
    if target.safe:
        return np.array(T_target, dtype=float), 1.0, target
    lo, hi = 0.0, 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if check_pose(model, interpolate_pose(T_safe, T_target, mid), force_W, check_lengths=check_lengths).safe:
            lo = mid
        else:
            hi = mid
    return interpolate_pose(T_safe, T_target, lo), lo, target

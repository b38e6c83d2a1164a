"""The receiver's aim: its target pose on the focal line for a sun vector, and whether to track.

The receiver axis lies on the line {C - t s} through the centre of curvature C, parallel to the sun
vector s, on the side away from the sun; its sun end sits at t = aim.top_distance_m (DESIGN.md).
+z of the receiver frame points along s. Spin about the axis is free; the target uses the smallest
rotation that takes the vertical to s, which is continuous over the whole upper hemisphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabletrack.geometry import T_from_Rt, rotation_between

from .mirror import useful_fractions


@dataclass(frozen=True)
class AimResult:
    """Target receiver poses for n sun vectors (arrays over the first axis).

    T_W_R: (n, 4, 4) target poses; center_m: (n, 3) receiver centres in W [m]; axis: (n, 3) unit
    receiver axes (toward the sun end, equal to s); sun_end_m, far_end_m: (n, 3) [m];
    useful_fraction: (n,) plan-area fraction of the field within the single-reflection limit [1];
    zone_useful_fraction: (n, n_zones) the same per zone; elevation_rad: (n,) [rad];
    trackable: (n,) bool; reason: (n,) str, empty where trackable.
    """

    sun_vector: np.ndarray
    T_W_R: np.ndarray
    center_m: np.ndarray
    axis: np.ndarray
    sun_end_m: np.ndarray
    far_end_m: np.ndarray
    elevation_rad: np.ndarray
    useful_fraction: np.ndarray
    zone_useful_fraction: np.ndarray
    trackable: np.ndarray
    reason: np.ndarray
    curvature_center_m: np.ndarray

    def __len__(self) -> int:
        return len(self.trackable)

    def subset(self, mask) -> "AimResult":
        """The results where ``mask`` (n,) is true (or at the given indices)."""
        return AimResult(**{k: (v[mask] if k != "curvature_center_m" else v) for k, v in self.__dict__.items()})


def pose_from_center_axis(center_m, axis, spin_from=None) -> np.ndarray:
    """(4, 4) pose with its origin at center (3,) [m] and +z_R along axis (3,) (any length): the
    smallest rotation from +z_W, as :func:`aim` turns the receiver, or from ``spin_from``'s (4, 4)
    z axis when given, so that the spin follows that pose."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    if spin_from is None:
        R = rotation_between(np.array([0.0, 0.0, 1.0]), a)
    else:
        R = rotation_between(spin_from[:3, 2], a) @ spin_from[:3, :3]
    return T_from_Rt(R, np.asarray(center_m, dtype=float))


def aim(plant, sun_vectors) -> AimResult:
    """Target receiver poses and trackability for sun vectors (n, 3) or (3,) in W.

    A sun position is not trackable, with the reason given, when: the sun is below
    ``aim.min_elevation_deg``; less than ``aim.min_useful_fraction`` of the field's plan area sees
    the sun within ``aim.max_incidence_deg`` (rays beyond it reflect twice); or the receiver (centre or
    either end) leaves the working volume.
    """
    s = np.atleast_2d(np.asarray(sun_vectors, dtype=float))
    if s.shape[-1] != 3 or s.ndim != 2:
        raise ValueError(f"sun_vectors must have shape (n, 3) or (3,), got {np.shape(sun_vectors)}")
    norms = np.linalg.norm(s, axis=-1)
    if np.any(~np.isfinite(norms)) or np.any(np.abs(norms - 1) > 1e-6):
        raise ValueError("sun_vectors must be finite unit vectors")
    c = np.asarray(plant.mirror.curvature_center_m, dtype=float)
    a = plant.aim
    length = plant.receiver.length_m
    t_top = a.top_distance_m
    sun_end = c - t_top * s
    center = c - (t_top + 0.5 * length) * s
    far_end = c - (t_top + length) * s
    R = rotation_between(np.broadcast_to([0.0, 0.0, 1.0], s.shape), s)
    T = T_from_Rt(R, center)
    elevation = np.arcsin(np.clip(s[:, 2], -1.0, 1.0))
    zone_frac, zone_area = useful_fractions(plant.mirror, s, np.radians(a.max_incidence_deg))
    frac = zone_frac @ zone_area / zone_area.sum()

    reason = np.full(len(s), "", dtype=object)
    ws = plant.workspace
    inside = ws.contains(center) & ws.contains(sun_end) & ws.contains(far_end)
    reason[~inside] = "receiver outside the working volume"
    low_frac = frac < a.min_useful_fraction
    for i in np.flatnonzero(low_frac):
        reason[i] = (f"only {100 * frac[i]:.0f} % of the field within {a.max_incidence_deg:g} deg incidence "
                     f"(needs {100 * a.min_useful_fraction:.0f} %)")
    low = elevation < np.radians(a.min_elevation_deg)
    for i in np.flatnonzero(low):
        below = "below the horizon" if elevation[i] < 0 else f"below the {a.min_elevation_deg:g} deg minimum"
        reason[i] = f"sun elevation {np.degrees(elevation[i]):.1f} deg {below}"
    return AimResult(sun_vector=s, T_W_R=T, center_m=center, axis=s.copy(), sun_end_m=sun_end, far_end_m=far_end,
                     elevation_rad=elevation, useful_fraction=frac, zone_useful_fraction=zone_frac,
                     trackable=reason == "", reason=reason.astype(str), curvature_center_m=c)

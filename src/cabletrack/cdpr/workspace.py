"""Workspace: wrench feasibility of receiver poses under wind, and the check of the year's trajectory.

A pose is wrench-feasible when the cables, within [tension_min, tension_max] and their length
range, balance the load (weight, hoses) plus wind from any horizontal direction up to the
site's design wind. Wind drag (statics.wind_force) acts at the receiver's centre. The direction
set is sampled at K directions; the sampled drag forces are scaled by 1 / cos(pi / K) so that
their polygon contains the whole circle of directions, and since the feasible wrench set of a
pose is convex, feasibility at the samples (and with no wind) implies it for every direction
and every lower speed (for a drag that does not depend on the direction; the receiver's
projected area does, by at most the end discs' share).

Per wind direction the catenary statics is linearised about the no-wind inverse kinematics
(the SQP step of ik.py: exact in the equilibrium to second order in the tension change);
``exact=True`` instead solves the full catenary IK for each direction.

The receiver's spin about its own axis is free (docs/conventions.md); the trajectory check uses
the aim poses of cabletrack.optics (spin = smallest rotation from vertical, continuous along a
trajectory) turned by a constant ``spin_offset_rad``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import robot_from_plant
from .ik import _cable_wrench, _force_derivative, _forces, _tension_bounds, inverse_kinematics
from .statics import distribute_tensions, structure_matrix, wind_force


@dataclass
class FeasibilityResult:
    """Wrench feasibility of poses (n,).

    feasible (n,) bool; margin_n (n,) the least distance of any tension to its bounds over the
    wind set [N] (negative: violated); reason (n,) str, the first failure (which cable, which
    bound, which wind direction, or the IK's reason); worst_wind_deg (n,) direction the wind
    blows toward, for the smallest margin [deg, east of north]; tension_max_n (n,) [N];
    length_min_m, length_max_m (n,) [m]; ik: the no-wind IKResult.
    """

    feasible: np.ndarray
    margin_n: np.ndarray
    reason: np.ndarray
    worst_wind_deg: np.ndarray
    tension_max_n: np.ndarray
    length_min_m: np.ndarray
    length_max_m: np.ndarray
    ik: object


def wind_directions(n_directions: int) -> np.ndarray:
    """Unit horizontal vectors (K, 3) toward which the wind blows, from north, clockwise."""
    th = 2 * np.pi * np.arange(n_directions) / n_directions
    return np.stack([np.sin(th), np.cos(th), np.zeros_like(th)], -1)


def _chunks(T, external_wrench, chunk: int):
    """Poses (n, 4, 4) and their external wrenches (n, 6) or None, in pieces of at most ``chunk`` poses
    (the batched IK's arrays grow with the batch)."""
    w = None if external_wrench is None else np.broadcast_to(external_wrench, (len(T), 6))
    for i in range(0, len(T), chunk):
        yield T[i:i + chunk], None if w is None else w[i:i + chunk]


def wrench_feasible(plant, T_W_R, *, wind_speed_m_s=None, n_directions: int = 16, external_wrench=None,
                    exact: bool = False, chunk: int = 2000) -> FeasibilityResult:
    """Whether the robot holds poses T_W_R (n, 4, 4) against wind from any horizontal direction.

    wind_speed_m_s: default the site's design wind [m/s]; n_directions: wind samples (>= 3);
    external_wrench: (n, 6) extra load [N, N m]; exact: full catenary IK per direction.
    """
    if n_directions < 3:
        raise ValueError(f"n_directions must be at least 3, got {n_directions}")
    T = np.asarray(T_W_R, dtype=float).reshape(-1, 4, 4)
    if len(T) > chunk:
        parts = [wrench_feasible(plant, Tk, wind_speed_m_s=wind_speed_m_s, n_directions=n_directions,
                                 external_wrench=wk, exact=exact, chunk=chunk)
                 for Tk, wk in _chunks(T, external_wrench, chunk)]
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        return FeasibilityResult(**{k: cat(k) for k in ("feasible", "margin_n", "reason", "worst_wind_deg",
                                                        "tension_max_n", "length_min_m", "length_max_m")},
                                 ik=[p.ik for p in parts])
    robot = robot_from_plant(plant)
    v = plant.site.design_wind_m_s if wind_speed_m_s is None else float(wind_speed_m_s)
    n = len(T)
    ik = inverse_kinematics(plant, T, external_wrench=external_wrench)
    dirs = wind_directions(n_directions)
    scale = 1.0 / np.cos(np.pi / n_directions)  # the force polygon circumscribes the circle
    feasible = ik.feasible.copy()
    margin = np.full(n, np.inf)
    worst = np.zeros(n)
    reason = ik.reason.astype(object)
    tmax = ik.tension_exit.max(-1)
    lo, hi = _tension_bounds(robot, ik.attachment_points_m, None)
    b = ik.attachment_points_m - T[:, None, :3, 3]
    if not exact:
        cat = ik.catenary
        f0 = _forces(cat, ik.e_h)
        df = _force_derivative(cat, ik.e_h)
        A = structure_matrix(df, b)
        w_eff = ik.wrench + _cable_wrench(f0 - ik.tensions[..., None] * df, b)
    names = list(robot.names)
    for k, d in enumerate(dirs):
        if v == 0 and k > 0:
            break
        vel = (v * np.sqrt(scale)) * d
        if exact:
            r = inverse_kinematics(plant, T, external_wrench=external_wrench, wind_velocity=np.broadcast_to(vel, (n, 3)))
            ok, mk, why, tk = r.feasible, np.min(np.minimum(r.tensions - lo, hi - r.tensions), -1), r.reason, r.tension_exit.max(-1)
        else:
            Fw = wind_force(plant, T[:, :3, 2], np.broadcast_to(vel, (n, 3)))
            w = w_eff.copy()
            w[:, :3] += Fw
            td = distribute_tensions(A, w, lo, hi, names=names)
            ok, mk, why = td.feasible, td.margin_n, td.reason
            tk = (td.tensions + (ik.tension_exit - ik.tensions)).max(-1)  # exit end carries w * rise more
        az = np.degrees(np.arctan2(d[0], d[1])) % 360
        newly = feasible & ~ok
        reason[newly] = [f"wind {v:.1f} m/s toward {az:.0f} deg: {x}" for x in np.asarray(why)[newly]]
        feasible &= ok
        better = mk < margin
        worst = np.where(better, az, worst)
        margin = np.minimum(margin, mk)
        tmax = np.maximum(tmax, tk)
    return FeasibilityResult(feasible=feasible, margin_n=margin, reason=reason.astype(str), worst_wind_deg=worst,
                             tension_max_n=tmax, length_min_m=ik.unstretched_lengths.min(-1),
                             length_max_m=ik.unstretched_lengths.max(-1), ik=ik)


def spin_pose(T_W_R, spin_offset_rad: float):
    """Turn poses (..., 4, 4) about their own +z axis by a constant angle [rad]."""
    c, s = np.cos(spin_offset_rad), np.sin(spin_offset_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.array(T_W_R, dtype=float, copy=True)
    T[..., :3, :3] = T[..., :3, :3] @ Rz
    return T


def year_check(plant, *, step: str = "15min", year: int = 2026, n_directions: int = 16, wind_speed_m_s=None,
               spin_offset_rad: float = 0.0, exact: bool = False) -> dict:
    """Wrench feasibility of every trackable sun position of a year (cabletrack.optics aim poses).

    Returns a dict: times (DatetimeIndex), T_W_R (n, 4, 4), result (FeasibilityResult),
    feasible_fraction, n_poses, n_infeasible, and the settings used.
    """
    from ..optics import year_trajectory

    times, aim = year_trajectory(plant, step=step, year=year)
    T = spin_pose(aim.T_W_R, spin_offset_rad)
    res = wrench_feasible(plant, T, wind_speed_m_s=wind_speed_m_s, n_directions=n_directions, exact=exact)
    return {"times": times, "T_W_R": T, "result": res, "n_poses": int(len(T)),
            "n_infeasible": int((~res.feasible).sum()),
            "feasible_fraction": float(res.feasible.mean()) if len(T) else float("nan"),
            "settings": {"step": step, "year": year, "n_directions": n_directions, "exact": exact,
                         "wind_speed_m_s": plant.site.design_wind_m_s if wind_speed_m_s is None else wind_speed_m_s,
                         "spin_offset_rad": spin_offset_rad}}


def aim_pose_grid(plant, azimuth_deg, elevation_deg):
    """Aim poses on a grid of sun azimuths/elevations [deg] (..., 4, 4), via cabletrack.optics.aim."""
    from ..optics import aim
    from ..sun import sun_vector_from_angles

    az, el = np.meshgrid(np.asarray(azimuth_deg, float), np.asarray(elevation_deg, float))
    s = sun_vector_from_angles(np.radians(az.ravel()), np.radians(el.ravel()))
    a = aim(plant, s)
    return az, el, a.T_W_R.reshape(az.shape + (4, 4))


def slice_poses(plant, x, y, z: float):
    """Poses on a horizontal slice, axis pointing from the centre toward the centre of curvature."""
    from ..geometry import T_from_Rt, rotation_between

    X, Y = np.meshgrid(np.asarray(x, float), np.asarray(y, float))
    p = np.stack([X, Y, np.full_like(X, z)], -1)
    C = np.asarray(plant.mirror.curvature_center_m, float)
    axis = C - p
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    R = rotation_between(np.broadcast_to([0.0, 0.0, 1.0], axis.shape), axis)
    return X, Y, T_from_Rt(R, p)


@dataclass
class PrestressResult:
    """Prestress capacity of poses (n,): capacity_n (n,) the highest floor [N] that every cable's
    tension can be kept at or above while the cables balance the load (no wind), to within
    ``resolution_n``; NaN where not even ``tension_min_n`` can be kept. tensions_n (n, m) [N]: the
    distribution at that floor."""

    capacity_n: np.ndarray
    tensions_n: np.ndarray
    resolution_n: float


def prestress_capacity(plant, T_W_R, *, iterations: int = 10, external_wrench=None, chunk: int = 2000) -> PrestressResult:
    """How much prestress the cables can hold at poses T_W_R (n, 4, 4): bisection on the tension floor
    of the catenary IK between ``tension_min_n`` and half of ``tension_max_n``.

    Why: wrench feasibility only asks for tensions above ``tension_min_n``; a pose where the slack-side
    ropes cannot be held much above it has them sagging (1.4 kN on 30 m of 1.05 kg/m rope sags about
    0.8 m, w L^2 / 8H), and a real rope's mass and stiffness errors then move the receiver by centimetres and tilt
    it (docs/simulation.md: mosaic-30m's December 21 afternoon with its first, 12 m lower exits,
    1.26 kN). A low capacity marks the poses a tower layout serves badly.
    """
    T = np.asarray(T_W_R, dtype=float).reshape(-1, 4, 4)
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    if len(T) > chunk:
        parts = [prestress_capacity(plant, Tk, iterations=iterations, external_wrench=wk, chunk=chunk)
                 for Tk, wk in _chunks(T, external_wrench, chunk)]
        return PrestressResult(np.concatenate([p.capacity_n for p in parts]),
                               np.concatenate([p.tensions_n for p in parts]), parts[0].resolution_n)
    tmin, tmax = plant.cable.tension_min_n, plant.cable.tension_max_n
    lo = np.full(len(T), float(tmin))
    hi = np.full(len(T), 0.5 * tmax)
    base = inverse_kinematics(plant, T, external_wrench=external_wrench)
    ok = np.asarray(base.feasible, bool)
    best = np.asarray(base.tensions, float).copy()
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        r = inverse_kinematics(plant, T, external_wrench=external_wrench, tension_floor_n=mid)
        f = np.asarray(r.feasible, bool)
        lo = np.where(f, mid, lo)
        hi = np.where(f, hi, mid)
        best[f] = np.asarray(r.tensions, float)[f]
    cap = np.where(ok, lo, np.nan)
    return PrestressResult(cap, best, float((0.5 * tmax - tmin) / 2 ** iterations))


def workspace_maps(plant, *, n_directions: int = 8, z_slices=(7.0, 10.0), grid_step_m: float = 1.0,
                   az_step_deg: float = 10.0, el_step_deg: float = 5.0) -> dict:
    """Feasibility maps: over the aim poses (sun azimuth x elevation) and on horizontal slices.

    Returns arrays: az_deg, el_deg, aim_margin_n (rows elevation, columns azimuth), aim_feasible;
    and per slice z: X, Y, margin_n, feasible (poses with the axis toward the centre of curvature).
    """
    el_min = plant.aim.min_elevation_deg
    az, el, T = aim_pose_grid(plant, np.arange(0.0, 360.0, az_step_deg), np.arange(el_min, 90.0, el_step_deg))
    r = wrench_feasible(plant, T.reshape(-1, 4, 4), n_directions=n_directions)
    out = {"az_deg": az, "el_deg": el, "aim_feasible": r.feasible.reshape(az.shape),
           "aim_margin_n": r.margin_n.reshape(az.shape), "slices": []}
    lo, hi = np.asarray(plant.workspace.min_m), np.asarray(plant.workspace.max_m)
    x = np.arange(lo[0], hi[0] + 1e-9, grid_step_m)
    y = np.arange(lo[1], hi[1] + 1e-9, grid_step_m)
    for z in z_slices:
        X, Y, Ts = slice_poses(plant, x, y, z)
        rs = wrench_feasible(plant, Ts.reshape(-1, 4, 4), n_directions=n_directions)
        out["slices"].append({"z": float(z), "X": X, "Y": Y, "feasible": rs.feasible.reshape(X.shape),
                              "margin_n": rs.margin_n.reshape(X.shape)})
    return out

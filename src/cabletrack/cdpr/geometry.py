"""Cable robot geometry: exit points, swivelling pulleys, attachment points, drum angles.

Each cable leaves its tower at a swivelling pulley. The swivel axis is vertical through the
plant's ``exit_m``; the rope arrives from the winch along that axis and first touches the
pulley at ``exit_m``, at the height of the pulley's centre. The pulley turns about the axis so
that its plane contains the cable: its centre sits at ``exit_m + r e_h`` (``e_h`` the horizontal
unit vector from ``exit_m`` toward the attachment point), the rope wraps over the top by the
angle ``beta`` and leaves tangent to the cable at

    p = exit_m + r (1 - d_z) e_h + r d_h e_z,      beta = pi/2 - atan2(d_z, d_h),

with ``(d_h, d_z)`` the cable's unit tangent at its upper end (the catenary's, not the chord's),
in the cable's vertical plane (Pott, "Cable-Driven Parallel Robots", Springer 2018, sec. 2.6,
pulley kinematics). With ``r = 0`` the exit is the fixed eyelet ``exit_m``.

The rope length a winch pays out is measured from ``exit_m``: wrap ``r beta`` (unstretched:
``r beta / (1 + T_A / EA)``) plus the free cable. Drum angle = that length / drum radius.
Frames and notation: docs/conventions.md (W: x east, y north, z up; pose T_W_R).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .catenary import G0
from .drum import Drum, drum_from_plant
from .supports import exit_flexibility

EZ = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class CableRobot:
    """The cable robot of a plant as arrays (SI units).

    exits_m (m, 3) [m] in W; attachments_m (m, 3) [m] in R; pulley_radius_m (m,) [m];
    ea_n [N] and weight_per_length_n_m [N/m]: one value for all cables, or (m,) per cable
    (``robot_from_plant(..., ea_n=, linear_mass_kg_per_m=)``); tension_min_n, tension_max_n [N];
    length_min_m, length_max_m [m]; drum_radius_m [m]; names (m,) str;
    drum: the layered drum (cdpr.drum.Drum) or None for an ideal one (angle = length / drum_radius_m);
    exit_flexibility_m_per_n (3m, 3m) [m/N]: the towers' compliance at the exits (cdpr.supports),
    None for rigid towers.
    """

    names: tuple
    exits_m: np.ndarray
    attachments_m: np.ndarray
    pulley_radius_m: np.ndarray
    ea_n: float | np.ndarray
    weight_per_length_n_m: float | np.ndarray
    tension_min_n: float
    tension_max_n: float
    length_min_m: float
    length_max_m: float
    drum_radius_m: float
    drum: "Drum | None" = None
    exit_flexibility_m_per_n: np.ndarray | None = None

    @property
    def n_cables(self) -> int:
        return len(self.names)

    def with_(self, **kw) -> "CableRobot":
        d = self.__dict__.copy()
        d.update(kw)
        return CableRobot(**d)


def robot_from_plant(plant, *, ea_n=None, linear_mass_kg_per_m=None) -> CableRobot:
    """The arrays of a plant's cable robot; ValueError if the plant has no cables.

    ea_n : optional (m,) [N] per-cable axial stiffness overriding ``plant.cable.ea_n``.
    linear_mass_kg_per_m : optional (m,) [kg/m] per-cable mass per unstretched length overriding
        ``plant.cable.linear_mass_kg_per_m`` (a plant file has one rope type; a twin's true
        cables differ from each other). Both broadcast over the cables in the vectorised models.
    """
    if isinstance(plant, CableRobot):
        return _with_ropes(plant, ea_n, linear_mass_kg_per_m)
    key = tuple(None if v is None else np.asarray(v, dtype=float).tobytes() for v in (ea_n, linear_mass_kg_per_m))
    hit = _ROBOTS.get((id(plant),) + key)
    if hit is not None and hit[0] is plant:
        return hit[1]
    robot = _with_ropes(_plant_robot(plant), ea_n, linear_mass_kg_per_m)
    _remember((id(plant),) + key, plant, robot)
    return robot


def _with_ropes(robot: CableRobot, ea_n, linear_mass_kg_per_m) -> CableRobot:
    kw = {}
    for name, v, field_, scale, bound in (("ea_n", ea_n, "ea_n", 1.0, "> 0"),
                                          ("linear_mass_kg_per_m", linear_mass_kg_per_m,
                                           "weight_per_length_n_m", G0, "> 0")):
        if v is None:
            continue
        a = np.asarray(v, dtype=float)
        if a.shape != (robot.n_cables,):
            raise ValueError(f"{name} must have shape ({robot.n_cables},) (one per cable), got {a.shape}")
        if not np.all(a > 0):
            raise ValueError(f"{name} must be {bound} for every cable, got {a.tolist()}")
        kw[field_] = a * scale
    return robot.with_(**kw) if kw else robot


def _remember(key, plant, robot) -> None:
    """Keep a plant's robot (read-only: it is shared); a few plants at a time in practice (the
    nominal and the true one), so the cache stays small."""
    for v in robot.__dict__.values():
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
    if len(_ROBOTS) >= 32:
        _ROBOTS.pop(next(iter(_ROBOTS)))
    _ROBOTS[key] = (plant, robot)


_ROBOTS: dict = {}  # (id(plant), ropes) -> (plant, CableRobot); plants are frozen, so each has one robot


def _plant_robot(plant) -> CableRobot:
    """The robot of a plant, built once per plant object (the kinematics ask for it at every call;
    the towers' flexibility alone took 0.2 ms)."""
    hit = _ROBOTS.get((id(plant), None, None))
    if hit is not None and hit[0] is plant:
        return hit[1]
    if not getattr(plant, "cables", None):
        raise ValueError(f"plant {getattr(plant, 'name', plant)!r} has no cables (a bench without a robot?)")
    c = plant.cable
    robot = CableRobot(
        names=tuple(k.name for k in plant.cables),
        exits_m=plant.exit_points_m,
        attachments_m=plant.attachment_points_m,
        pulley_radius_m=np.array([k.pulley_radius_m for k in plant.cables], dtype=float),
        ea_n=float(c.ea_n), weight_per_length_n_m=float(c.linear_mass_kg_per_m * G0),
        tension_min_n=float(c.tension_min_n), tension_max_n=float(c.tension_max_n),
        length_min_m=float(c.length_min_m), length_max_m=float(c.length_max_m),
        drum_radius_m=float(plant.winch.drum_radius_m),
        drum=drum_from_plant(plant) if plant.winch.turns_per_layer is not None else None,
        exit_flexibility_m_per_n=exit_flexibility(plant))
    _remember((id(plant), None, None), plant, robot)
    return robot


_KERNEL_ARRAYS: dict = {}  # id(robot) -> (robot, arrays), for the shared (cached) robots


def kernel_arrays(robot: CableRobot):
    """(exits (m, 3) [m], r, ea, w (m,) [m, N, N/m]) contiguous, as the compiled kernels take them."""
    hit = _KERNEL_ARRAYS.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1]
    m = robot.n_cables
    arr = lambda x, shape: np.ascontiguousarray(np.broadcast_to(np.asarray(x, float), shape))  # noqa: E731
    out = (arr(robot.exits_m, (m, 3)), arr(robot.pulley_radius_m, (m,)), arr(robot.ea_n, (m,)),
           arr(robot.weight_per_length_n_m, (m,)))
    if any(robot is r for _, r in _ROBOTS.values()):
        if len(_KERNEL_ARRAYS) >= 32:
            _KERNEL_ARRAYS.pop(next(iter(_KERNEL_ARRAYS)))
        _KERNEL_ARRAYS[id(robot)] = (robot, out)
    return out


def attachment_points_world(robot: CableRobot, T_W_R) -> np.ndarray:
    """Attachment points in W, (..., m, 3) [m], for poses T_W_R (..., 4, 4)."""
    T = np.asarray(T_W_R, dtype=float)
    return np.einsum("...ij,mj->...mi", T[..., :3, :3], robot.attachments_m) + T[..., None, :3, 3]


def horizontal_frame(robot: CableRobot, B_W):
    """Horizontal distance D (..., m) [m] and unit vector e_h (..., m, 3) from each exit toward B."""
    d = np.asarray(B_W) - robot.exits_m
    dh = d.copy()
    dh[..., 2] = 0.0
    D = np.linalg.norm(dh, axis=-1)
    Ds = np.where(D > 1e-12, D, 1.0)
    e_h = np.where((D > 1e-12)[..., None], dh / Ds[..., None], np.array([1.0, 0.0, 0.0]))
    return D, e_h


def pulley_exit(robot: CableRobot, e_h, tangent_a):
    """Exit point on the swivelling pulley for a cable tangent at its upper end.

    Parameters: e_h (..., m, 3) horizontal unit vectors; tangent_a (..., m, 2) unit (d_h, d_z).
    Returns (p (..., m, 3) [m] in W, wrap angle beta (..., m) [rad]).
    """
    r = robot.pulley_radius_m
    dh, dzt = tangent_a[..., 0], tangent_a[..., 1]
    p = robot.exits_m + (r * (1.0 - dzt))[..., None] * e_h + (r * dh)[..., None] * EZ
    beta = 0.5 * np.pi - np.arctan2(dzt, dh)
    return p, beta


def spans(robot: CableRobot, B_W, tangent_a):
    """Cable spans from the pulley exit to B: (dx, dz (..., m) [m], p (..., m, 3), beta, e_h)."""
    D, e_h = horizontal_frame(robot, B_W)
    p, beta = pulley_exit(robot, e_h, tangent_a)
    r = robot.pulley_radius_m
    dx = D - r * (1.0 - tangent_a[..., 1])
    dz = np.asarray(B_W)[..., 2] - p[..., 2]
    return np.maximum(dx, 0.0), dz, p, beta, e_h


def straight_tangent(robot: CableRobot, B_W) -> np.ndarray:
    """Unit (d_h, d_z) (..., m, 2) of a straight cable leaving its swivelling pulley toward B.

    The straight cable is the tangent from B to the pulley's circle (centre ``exit_m + r e_h``,
    radius r, in the cable's vertical plane), leaving over the top: with q = (D - r, Dz) from the
    centre to B, rho = |q| and the tangent length l = sqrt(rho^2 - r^2), q = l u + r n (n = u turned
    by +90 deg), so u = (l q - r n(q)) / rho^2. The exact fixed point of "tangent = direction from
    the exit point to B" (pulley_exit), in closed form.
    """
    d = np.asarray(B_W) - robot.exits_m
    r = robot.pulley_radius_m
    qh, qz = np.hypot(d[..., 0], d[..., 1]) - r, d[..., 2]
    rho2 = qh * qh + qz * qz
    ell = np.sqrt(np.maximum(rho2 - r * r, 0.0))
    return np.stack([(ell * qh + r * qz) / rho2, (ell * qz - r * qh) / rho2], axis=-1)


def chord_tangent(robot: CableRobot, B_W) -> np.ndarray:
    """Unit (d_h, d_z) of the straight line from exit_m to B, (..., m, 2)."""
    d = np.asarray(B_W) - robot.exits_m
    D = np.hypot(d[..., 0], d[..., 1])
    n = np.hypot(D, d[..., 2])
    return np.stack([D / n, d[..., 2] / n], axis=-1)


def drum_angles(robot: CableRobot, unstretched_lengths) -> np.ndarray:
    """Drum angle [rad] for a paid-out unstretched length [m] (measured from exit_m); with the rope's
    layers where the plant's drum has them (cdpr.drum)."""
    if robot.drum is not None:
        return robot.drum.angle_from_length(unstretched_lengths)
    return np.asarray(unstretched_lengths, dtype=float) / robot.drum_radius_m


def plane_to_world(p_exit, e_h, xz):
    """Points (..., n, 2) in a cable's plane (horizontal from the exit, height) to W (..., n, 3)."""
    return (np.asarray(p_exit)[..., None, :] + xz[..., 0:1] * np.asarray(e_h)[..., None, :]
            + xz[..., 1:2] * EZ)

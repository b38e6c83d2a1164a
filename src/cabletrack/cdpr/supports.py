"""Compliant towers: where the cable exits go when the cables pull on their towers.

Each tower is a vertical cantilever clamped at its foot (uniform E I and E A, the same in every
horizontal direction: a tube or a square lattice), optionally held at its top by guy wires lumped
as one horizontal spring ``k_g``. A tower carries cables at several heights (mosaic-30m: 20 and
10 m above the foot), so its compliance is the cantilever's flexibility between those points:
a horizontal force at height ``b`` moves the point at height ``a`` by (Euler-Bernoulli,
e.g. Roark's Formulas for Stress and Strain, 8th ed., table 8.1 case 1a)

    c_h(a, b) = x^2 (3 y - x) / (6 E I),   x = min(a, b), y = max(a, b),

so the top's own stiffness is the familiar 3 E I / L^3; a vertical force moves it by
``c_v(a, b) = min(a, b) / (E A)``. The guys add a spring at the top height ``h``: its reaction
``-k_g u_h`` gives ``C = C0 - k_g c0(., h) c0(h, .) / (1 + k_g c0(h, h))``.

The force a cable puts on its tower is the pulley's axle load: the free cable pulls with its exit
tension along its tangent toward the receiver, and the rope to the winch (down the swivel axis,
to a winch at the tower's foot, geometry.py) pulls straight down with the same tension (an ideal
pulley; friction changes it by about 2 %, cdpr.chain). The pulley's offset from the tower's axis
(its radius, 0.1 m) and the tilt of the swivel axis as the tower leans (about 1e-3 rad) are left
out. Frames: docs/conventions.md (W, z up).
"""

from __future__ import annotations

import numpy as np

EZ = np.array([0.0, 0.0, 1.0])


def cantilever_flexibility(heights_m, bending_stiffness_n_m2, axial_stiffness_n, *, top_height_m=None,
                           guy_stiffness_n_per_m: float = 0.0):
    """Flexibility between points of a clamped vertical cantilever.

    heights_m : (k,) [m] heights above the foot of the loaded points.
    bending_stiffness_n_m2 : E I [N m^2]; axial_stiffness_n : E A [N].
    top_height_m : [m] where the guys hold the tower (default the highest point); guy_stiffness_n_per_m [N/m].

    Returns (C_h (k, k) [m/N], horizontal, the same for x and y; C_v (k, k) [m/N], vertical).
    """
    z = np.asarray(heights_m, dtype=float)
    if z.ndim != 1 or np.any(z < 0) or not np.all(np.isfinite(z)):
        raise ValueError(f"heights_m must be a (k,) array of finite heights >= 0 [m], got {z}")

    def c_h(a, b):
        x, y = np.minimum(a, b), np.maximum(a, b)
        return x * x * (3.0 * y - x) / (6.0 * bending_stiffness_n_m2)

    C_h = c_h(z[:, None], z[None, :])
    if guy_stiffness_n_per_m > 0:
        h = float(np.max(z) if top_height_m is None else top_height_m)
        ch = c_h(z, h)
        C_h = C_h - guy_stiffness_n_per_m * np.outer(ch, ch) / (1.0 + guy_stiffness_n_per_m * c_h(h, h))
    C_v = np.minimum(z[:, None], z[None, :]) / axial_stiffness_n
    return C_h, C_v


def exit_flexibility(plant) -> np.ndarray | None:
    """(3m, 3m) [m/N] flexibility of the plant's cable exits: displacement of exit i (x, y, z) per
    force on the tower at exit j; zero between towers and for towers without a ``structure``.
    None when every tower is rigid (the model is then the rigid one, bit for bit)."""
    m = len(plant.cables)
    C = np.zeros((m, 3, m, 3))
    any_compliant = False
    for t in plant.towers:
        if t.structure is None:
            continue
        idx = [i for i, c in enumerate(plant.cables) if c.tower == t.name]
        if not idx:
            continue
        any_compliant = True
        s = t.structure
        z = np.array([plant.cables[i].exit_m[2] for i in idx]) - t.base_m[2]
        C_h, C_v = cantilever_flexibility(np.maximum(z, 0.0), s.bending_stiffness_n_m2, s.axial_stiffness_n,
                                          top_height_m=t.height_m, guy_stiffness_n_per_m=s.guy_stiffness_n_per_m)
        ii = np.array(idx)
        for a in (0, 1):
            C[ii[:, None], a, ii[None, :], a] = C_h
        C[ii[:, None], 2, ii[None, :], 2] = C_v
    return C.reshape(3 * m, 3 * m) if any_compliant else None


def tower_forces(tension_exit, tangent_exit) -> np.ndarray:
    """Forces (..., m, 3) [N] of the cables on their towers at the exits: T (u - e_z), with T (..., m)
    [N] the exit tension and u (..., m, 3) the unit tangent from the pulley toward the receiver."""
    T = np.asarray(tension_exit, dtype=float)[..., None]
    return T * (np.asarray(tangent_exit, dtype=float) - EZ)


def exit_displacements(flexibility, forces) -> np.ndarray:
    """Exit displacements (..., m, 3) [m] for tower forces (..., m, 3) [N] and a (3m, 3m) flexibility."""
    F = np.asarray(forces, dtype=float)
    return np.einsum("ij,...j->...i", flexibility, F.reshape(F.shape[:-2] + (-1,))).reshape(F.shape)

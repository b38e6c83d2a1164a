"""Geometry of the fixed spherical mirror field: surface points, normals, reflection, incidence.

A sphere of radius rho centred at C reflects the sun (unit vector s toward the sun) onto the line
{C - t s}; a ray meeting the mirror at incidence theta crosses that line at t = rho / (2 cos theta)
(paraxial caustic of a spherical mirror, e.g. [1] ch. 5). Zones of concentric spheres share that line.

References
----------
[1] W. T. Welford and R. Winston, "High Collection Nonimaging Optics", Academic Press, 1989.
[2] DESIGN.md, "Optics in one paragraph".
"""

from __future__ import annotations

import numpy as np


def surface_points(center, sphere_radius, plan_xy) -> np.ndarray:
    """Points (..., 3) [m] of the lower half of a sphere above given plan positions.

    center: (3,) centre of curvature C in W [m]; sphere_radius: rho [m];
    plan_xy: (..., 2) horizontal positions in W [m]. NaN where the plan point lies outside the sphere.
    """
    c = np.asarray(center, dtype=float)
    xy = np.asarray(plan_xy, dtype=float)
    d2 = np.sum((xy - c[:2]) ** 2, axis=-1)
    with np.errstate(invalid="ignore"):
        z = c[2] - np.sqrt(sphere_radius**2 - d2)
    return np.concatenate([xy, z[..., None]], axis=-1)


def field_height(mirror, plan_xy) -> np.ndarray:
    """Height (...) [m] of the mirror field's surface above plan positions (..., 2) in W: the zone's
    sphere within its annulus, the ground (0) outside the field."""
    c = np.asarray(mirror.curvature_center_m, dtype=float)
    xy = np.asarray(plan_xy, dtype=float)
    r = np.linalg.norm(xy - c[:2], axis=-1)
    z = np.zeros(r.shape)
    for zone in mirror.zones:
        inside = (r >= zone.inner_radius_m) & (r <= zone.outer_radius_m)
        z = np.where(inside, surface_points(c, zone.sphere_radius_m, xy)[..., 2], z)
    return z


def inward_normals(center, sphere_radius, points) -> np.ndarray:
    """Unit normals (..., 3) of the sphere at ``points``, pointing toward the centre (the reflecting side)."""
    return (np.asarray(center, dtype=float) - np.asarray(points, dtype=float)) / sphere_radius


def reflect(directions, normals) -> np.ndarray:
    """Mirror reflection of propagation directions (..., 3) about unit normals (..., 3)."""
    d = np.asarray(directions, dtype=float)
    n = np.asarray(normals, dtype=float)
    return d - 2.0 * np.sum(d * n, axis=-1, keepdims=True) * n


def cos_incidence(sun_vector, normals) -> np.ndarray:
    """Cosine of the incidence angle (..., ) between the sun direction and the reflecting-side normal."""
    return np.sum(np.asarray(sun_vector, dtype=float) * np.asarray(normals, dtype=float), axis=-1)


def focal_distance(sphere_radius, cos_theta) -> np.ndarray:
    """Distance t [m] from C along -s where a ray of incidence theta crosses the focal line: rho / (2 cos theta)."""
    with np.errstate(divide="ignore"):
        return sphere_radius / (2.0 * np.asarray(cos_theta, dtype=float))


def zone_plan_samples(zone, n_radial: int = 24, n_azimuthal: int = 72):
    """Plan positions (n, 2) relative to C's plan position, and their plan-area weights (n,) [m^2].

    A midpoint rule in (r, phi) over the zone's annulus; used for area fractions.
    """
    r_edges = np.linspace(zone.inner_radius_m, zone.outer_radius_m, n_radial + 1)
    r = 0.5 * (r_edges[1:] + r_edges[:-1])
    phi = (np.arange(n_azimuthal) + 0.5) * 2 * np.pi / n_azimuthal
    R, P = np.meshgrid(r, phi, indexing="ij")
    area = (0.5 * (r_edges[1:] ** 2 - r_edges[:-1] ** 2))[:, None] * (2 * np.pi / n_azimuthal) * np.ones_like(P)
    xy = np.stack([R * np.cos(P), R * np.sin(P)], axis=-1).reshape(-1, 2)
    return xy, area.reshape(-1)


def useful_fractions(mirror, sun_vectors, max_incidence_rad: float, n_radial: int = 12, n_azimuthal: int = 36):
    """Fraction of each zone's plan area whose incidence angle is within ``max_incidence_rad``.

    mirror: cabletrack.plant.MirrorField; sun_vectors: (n, 3) unit vectors in W.
    Returns (n, n_zones) fractions [1] and the plan areas of the zones (n_zones,) [m^2].
    Beyond the single-reflection limit (60 degrees, DESIGN.md) a ray meets the mirror again.
    """
    s = np.atleast_2d(np.asarray(sun_vectors, dtype=float))
    c = np.asarray(mirror.curvature_center_m, dtype=float)
    fractions, areas = [], []
    cos_max = np.cos(max_incidence_rad)
    for zone in mirror.zones:
        xy, w = zone_plan_samples(zone, n_radial, n_azimuthal)
        p = surface_points(c, zone.sphere_radius_m, xy + c[:2])
        n = inward_normals(c, zone.sphere_radius_m, p)
        ok = (s @ n.T) >= cos_max  # (n_sun, n_samples)
        fractions.append(ok @ w / w.sum())
        areas.append(w.sum())
    return np.stack(fractions, axis=-1), np.array(areas)

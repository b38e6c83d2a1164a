"""Ray tracing of the field: every ray within 60 degrees of incidence crosses the receiver's axis."""

import numpy as np
import pytest

from cabletrack.optics import (aim, cos_incidence, focal_distance, inward_normals, reflect, surface_points,
                               useful_fractions)
from cabletrack.sun import sun_vector_from_angles

SEED = 7


def _random_plan_points(rng, zone, n):
    # Uniform in area over the annulus.
    r = np.sqrt(rng.uniform(zone.inner_radius_m**2, zone.outer_radius_m**2, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.c_[r * np.cos(phi), r * np.sin(phi)]


@pytest.mark.parametrize("az_deg,el_deg", [(180, 70.8), (90, 30), (250, 45), (135, 89.9), (0, 90)])
def test_reflected_rays_cross_the_receiver_axis(mosaic, az_deg, el_deg):
    rng = np.random.default_rng(SEED)
    s = sun_vector_from_angles(np.radians(az_deg), np.radians(el_deg))
    c = np.array(mosaic.mirror.curvature_center_m)
    checked = 0
    for zone in mosaic.mirror.zones:
        p = surface_points(c, zone.sphere_radius_m, _random_plan_points(rng, zone, 2000) + c[:2])
        n = inward_normals(c, zone.sphere_radius_m, p)
        cos_t = cos_incidence(s, n)
        keep = cos_t >= np.cos(np.radians(60))
        p, n, cos_t = p[keep], n[keep], cos_t[keep]
        r = reflect(np.broadcast_to(-s, p.shape), n)
        # Solve p + u r = c - t s for (u, t) in the least-squares sense, then measure the miss.
        A = np.stack([r, np.broadcast_to(s, r.shape)], axis=-1)  # (n, 3, 2)
        rhs = c - p
        ut = np.linalg.solve(np.einsum("nki,nkj->nij", A, A), np.einsum("nki,nk->ni", A, rhs)[..., None])[..., 0]
        miss = p + ut[:, :1] * r - (c - ut[:, 1:] * s)
        assert np.max(np.linalg.norm(miss, axis=1)) < 1e-9
        assert np.all(ut[:, 0] > 0)  # the reflected ray travels forward to the line
        # ... and it crosses where the caustic formula says: t = rho / (2 cos theta).
        np.testing.assert_allclose(ut[:, 1], focal_distance(zone.sphere_radius_m, cos_t), rtol=1e-9)
        checked += len(p)
    assert checked > 1000


def test_useful_fraction_limits(mosaic):
    # Sun at the zenith: incidence at plan radius r is asin(r / rho) < 60 deg for every zone here.
    frac, areas = useful_fractions(mosaic.mirror, [[0, 0, 1.0]], np.radians(60))
    np.testing.assert_allclose(frac, 1.0)
    np.testing.assert_allclose(areas.sum(), np.pi * 15.0**2, rtol=1e-12)
    # Sun at the horizon: incidence is at least 90 deg minus the surface slope (< 60 deg) everywhere
    # it faces the sun, so nothing is within 30 deg ... use 30 deg: the bowl's slopes stay under 57 deg.
    frac, _ = useful_fractions(mosaic.mirror, [[1.0, 0, 0]], np.radians(30))
    np.testing.assert_allclose(frac, 0.0)


def test_zone_incidence_at_zenith_is_asin_r_over_rho(mosaic):
    c = np.array(mosaic.mirror.curvature_center_m)
    zone = mosaic.mirror.zones[-1]
    p = surface_points(c, zone.sphere_radius_m, [[zone.outer_radius_m, 0.0]])
    theta = np.arccos(cos_incidence([0, 0, 1.0], inward_normals(c, zone.sphere_radius_m, p)))
    assert theta[0] == pytest.approx(np.arcsin(zone.outer_radius_m / zone.sphere_radius_m), abs=1e-12)


def test_field_height_is_each_zones_sphere_and_the_ground_outside(mosaic):
    from cabletrack.optics import field_height

    m = mosaic.mirror
    c = np.array(m.curvature_center_m)
    xy = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 14.99], [-20.0, 0.0]]) + c[:2]
    rho = {z.name: z.sphere_radius_m for z in m.zones}
    want = [c[2] - rho["cap"], c[2] - np.sqrt(rho["cap"] ** 2 - 25.0),
            c[2] - np.sqrt(rho["ring-2"] ** 2 - 14.99 ** 2), 0.0]
    np.testing.assert_allclose(field_height(m, xy), want, atol=1e-12)
    assert field_height(m, xy[None]).shape == (1, 4)

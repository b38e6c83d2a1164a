"""Tests of cabletrack.sim.render.radiometry: the LEDs' flux against the camera equation, their spots centred on their projection."""

from __future__ import annotations

import numpy as np
import pytest

from cabletrack.camera import camera_from_plant
from cabletrack.geometry import T_from_Rt, rotation_between
from cabletrack.sim.render import SceneModel, SensorModel, render_view

DARK = SceneModel(glints=False, receiver_suns=0.0, sky_radiance_w_m2_sr_nm=0.0)


def _pose(center, axis=(0.0, 0.0, 1.0)):
    R = rotation_between(np.array([0.0, 0.0, 1.0]), np.asarray(axis, float))
    return T_from_Rt(R, np.asarray(center, float))


def test_led_flux_follows_the_camera_equation(mosaic):
    """Noiseless frame in the dark (only the LEDs give light, black level 0): the frame's total equals
    the sum over the visible LEDs of I(theta) A_ap / d^2 T QE t / (h c / lambda), in DN times the gain."""
    sensor = SensorModel(hot_pixels=0, black_level_dn=0.0, bit_depth=16)
    T = _pose((0.0, 3.0, 8.0))
    r = render_view(mosaic, "e-low", T, None, sensor=sensor, scene=DARK, noise=False)
    L = r.leds
    pc = mosaic.camera("e-low")
    a_ap = np.pi * (pc.focal_length_m / (2 * sensor.f_number)) ** 2
    photon = 6.62607015e-34 * 299792458.0 / 850e-9
    m = np.array([np.log(0.5) / np.log(np.cos(np.radians(l.half_angle_deg))) for l in mosaic.receiver.leds])
    intensity = 0.5 * np.clip(np.cos(L.emission_angle_rad), 0, None) ** m
    expected_e = np.where(L.visible, intensity * a_ap / L.distance_m ** 2 * 0.9 * 0.3 * 20e-6 / photon, 0.0)
    np.testing.assert_allclose(L.flux_e, expected_e, rtol=1e-9)
    assert L.visible.sum() >= 4
    assert r.image.astype(float).sum() * sensor.electrons_per_dn == pytest.approx(expected_e.sum(), rel=0.01)
    # The exact position is the projection of the LED, and the noiseless spot is centred on it.
    cam = camera_from_plant(pc)
    uv_true, _ = cam.project((T[:3, :3] @ mosaic.led_positions_m.T).T + T[:3, 3])
    np.testing.assert_allclose(L.uv[L.visible], uv_true[L.visible])
    cand = np.flatnonzero(L.visible)
    sep = [np.min(np.hypot(*(L.uv[cand[cand != i]] - L.uv[i]).T)) for i in cand]
    i = int(cand[np.argmax(sep)])
    assert max(sep) > 15
    u, v = np.round(L.uv[i]).astype(int)
    yy, xx = np.mgrid[v - 6:v + 7, u - 6:u + 7]
    w = r.image[v - 6:v + 7, u - 6:u + 7].astype(float)
    assert (w * xx).sum() / w.sum() == pytest.approx(L.uv[i, 0], abs=0.02)
    assert (w * yy).sum() / w.sum() == pytest.approx(L.uv[i, 1], abs=0.02)

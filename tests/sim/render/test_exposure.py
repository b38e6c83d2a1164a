"""Tests of cabletrack.sim.render.exposure: auto-exposure puts the brightest LED at its target."""

from __future__ import annotations

import numpy as np

from cabletrack.geometry import T_from_Rt, rotation_between
from cabletrack.sim.render import SceneModel, SensorModel, render_view

DARK = SceneModel(glints=False, receiver_suns=0.0, sky_radiance_w_m2_sr_nm=0.0)


def _pose(center, axis=(0.0, 0.0, 1.0)):
    R = rotation_between(np.array([0.0, 0.0, 1.0]), np.asarray(axis, float))
    return T_from_Rt(R, np.asarray(center, float))


def test_auto_exposure_puts_the_brightest_led_at_the_target(mosaic):
    from cabletrack.sim.render import auto_exposure

    T = _pose((0.0, 3.0, 8.0))
    sensor = SensorModel(bit_depth=12, hot_pixels=0)
    t = auto_exposure(mosaic, "n-high", T, sensor=sensor, scene=DARK, target_fraction=0.5)
    assert 1e-7 < t < 1e-3
    from dataclasses import replace

    r = render_view(mosaic, "n-high", T, None, sensor=replace(sensor, exposure_s=t), scene=DARK, noise=False)
    L = r.leds
    # The brightest spot's peak, wherever it falls on the pixel grid, is within the range of a
    # pixel-centred spot (the target) and one centred on a pixel corner.
    frac = L.peak_e[L.visible].max() / sensor.full_well_e
    assert 0.5 * 0.55 < frac <= 0.5 * 1.001

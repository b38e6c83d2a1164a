"""Tests of cabletrack.sim.render.readout: noise and quantisation statistics, bit depth, analog gain."""

from __future__ import annotations

import numpy as np
import pytest

from cabletrack.geometry import T_from_Rt, rotation_between
from cabletrack.sim.render import SceneModel, SensorModel, receiver_pose, render_view, sun_vector_at

DARK = SceneModel(glints=False, receiver_suns=0.0, sky_radiance_w_m2_sr_nm=0.0)


def _pose(center, axis=(0.0, 0.0, 1.0)):
    R = rotation_between(np.array([0.0, 0.0, 1.0]), np.asarray(axis, float))
    return T_from_Rt(R, np.asarray(center, float))


def test_noise_and_quantisation_statistics(mosaic):
    """A flat dark patch: mean at black level + signal, variance = (shot + read) / g^2 + 1/12."""
    sensor = SensorModel(bit_depth=12, hot_pixels=0)
    T = _pose((0.0, 3.0, 8.0))
    sky = SceneModel(glints=False, sky_radiance_w_m2_sr_nm=2.0)  # a bright sky: shot noise matters
    # s-high: the patch (top left) is open sky, crossed by no cable or tower.
    r = render_view(mosaic, "s-high", T, None, sensor=sensor, scene=sky, seed=5)
    r0 = render_view(mosaic, "s-high", T, None, sensor=sensor, scene=sky, noise=False)
    patch = r.image[50:250, 50:450].astype(float)
    mean0 = r0.image[50:250, 50:450].astype(float).mean()
    g = sensor.electrons_per_dn
    signal_e = (patch.mean() - sensor.black_level_dn) * g
    expected_var = (max(signal_e, 0) + sensor.read_noise_e ** 2) / g ** 2 + 1 / 12
    assert patch.mean() == pytest.approx(mean0, abs=0.5)  # the noiseless frame is rounded once
    assert np.ptp(r0.image[50:250, 50:450]) <= 1  # a flat patch
    assert patch.var() == pytest.approx(expected_var, rel=0.1)
    assert r.image.dtype == np.uint16 and r.image.max() <= 4095


def test_twelve_bit_render_is_detected(mosaic):
    from cabletrack.vision import detect_leds

    s = sun_vector_at(mosaic, "2026-12-21T11:40:00Z")  # sun + 4 glints in n-low (docs/vision.md figure)
    T, _ = receiver_pose(mosaic, s)
    r = render_view(mosaic, "n-low", T, s, sensor=SensorModel(bit_depth=12), seed=2)
    assert r.sun_uv is not None and len(r.glints_uv) >= 1
    det = detect_leds(r.image)
    assert det.info.bit_depth == 12 and det.info.saturation_dn == 4095
    L = r.leds
    well = np.flatnonzero(L.well_exposed)
    assert len(well) >= 2
    for i in well:
        assert np.min(np.hypot(det.x - L.uv[i, 0], det.y - L.uv[i, 1])) < 0.1
    vis = L.uv[L.visible]
    for x, y in det.xy:
        assert np.min(np.hypot(vis[:, 0] - x, vis[:, 1] - y)) < 1.5


def test_analog_gain_scales_the_codes_and_saturates_earlier(mosaic):
    T = _pose((0.0, 3.0, 8.0))
    base = SensorModel(bit_depth=16, hot_pixels=0, black_level_dn=0.0)
    from dataclasses import replace

    # s-high, 25 m from the LEDs: the brightest peak is below half the full well, so that at gain 2
    # nothing saturates and the codes double.
    r1 = render_view(mosaic, "s-high", T, None, sensor=base, scene=DARK, noise=False)
    r2 = render_view(mosaic, "s-high", T, None, sensor=replace(base, gain=2.0), scene=DARK, noise=False)
    # 16-bit rounding of each pixel: sums agree to about a code per lit pixel.
    lit = r1.image > 0
    assert r2.image.astype(float).sum() == pytest.approx(2 * r1.image.astype(float).sum(), rel=2e-3)
    assert lit.sum() > 20
    assert replace(base, gain=4.0).saturation_e == pytest.approx(base.full_well_e / 4)
    with pytest.raises(ValueError, match="gain"):
        render_view(mosaic, "s-high", T, None, sensor=replace(base, gain=0.0))

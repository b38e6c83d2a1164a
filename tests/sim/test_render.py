"""Renderer: radiometry against the camera equation, spot position against the projection,
occlusion by the receiver's own body, the sun in view, quantisation and noise statistics."""

from __future__ import annotations

import numpy as np
import pytest

from cabletrack.camera import camera_from_plant
from cabletrack.geometry import T_from_Rt, rotation_between
from cabletrack.sim.render import (SensorModel, SceneModel, add_spot, led_visibility, receiver_pose, render_view,
                                   sun_vector_at)

DARK = SceneModel(glints=False, receiver_suns=0.0, sky_radiance_w_m2_sr_nm=0.0)


def _pose(center, axis=(0.0, 0.0, 1.0)):
    R = rotation_between(np.array([0.0, 0.0, 1.0]), np.asarray(axis, float))
    return T_from_Rt(R, np.asarray(center, float))


def test_add_spot_integrates_to_the_flux_and_centres_on_the_point():
    img = np.zeros((60, 60))
    add_spot(img, 30.3, 25.8, 1000.0, 0.9, halo_fraction=0.05, halo_sigma=3.0)
    assert img.sum() == pytest.approx(1000.0, rel=1e-6)
    yy, xx = np.mgrid[:60, :60]
    assert (img * xx).sum() / img.sum() == pytest.approx(30.3, abs=1e-6)
    assert (img * yy).sum() / img.sum() == pytest.approx(25.8, abs=1e-6)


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


def test_receiver_body_hides_an_led_behind_it(mosaic):
    """With the radial LED rings (radius 0.55 m > body radius 0.4 m) the body never hides an LED that
    faces the camera, so a test LED is added at the mirror end, 0.2 m off the axis and pointing along
    +z, and the camera looks down the axis from beyond the sun end: the body lies on its line of sight.
    Turned side-on, the same LED is seen."""
    from cabletrack.plant import plant_from_dict

    data = mosaic.model_dump()
    data["receiver"]["leds"][8].update(position_m=(0.0, 0.2, -2.1), direction=(0.0, 0.0, 1.0))
    plant = plant_from_dict(data)
    cam = camera_from_plant(plant.camera("e-low"))
    K = -cam.T_C_W[:3, :3].T @ cam.T_C_W[:3, 3]
    c = np.array([0.0, 3.0, 8.0])
    to_cam = (K - c) / np.linalg.norm(K - c)
    v = led_visibility(plant, cam, _pose(c, to_cam))
    assert v["hidden_by"][8] == "receiver"
    assert np.cos(v["emission_angle_rad"][8]) > 0.99
    side = np.cross(to_cam, [0.0, 0.0, 1.0])
    v2 = led_visibility(plant, cam, _pose(c, side / np.linalg.norm(side)))
    assert v2["hidden_by"][8] != "receiver"
    assert not np.any(v2["hidden_by"] == "receiver")


def test_sun_in_view_is_a_saturated_disk_with_the_right_size(mosaic):
    s = sun_vector_at(mosaic, "2026-12-21T11:00:00Z")  # low SSE sun in n-low, no cable across it
    T, note = receiver_pose(mosaic, s)
    assert note == ""
    r = render_view(mosaic, "n-low", T, s, seed=3)
    assert r.sun_uv is not None
    u, v = np.round(r.sun_uv).astype(int)
    cam = r.camera
    f = cam.K[0, 0]
    assert r.sun_radius_px == pytest.approx(4.65e-3 * f, rel=1e-9)
    disk = r.image[v - 4:v + 5, u - 4:u + 5]
    assert np.all(disk == 255)
    # The column through the sun carries smear well above the background far from the sun.
    far_col = r.image[:, u + 300] if u + 300 < cam.width else r.image[:, u - 300]
    col = r.image[:, u]
    assert np.median(col) > np.median(far_col) + 2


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


def test_bad_inputs_raise(mosaic):
    with pytest.raises(ValueError, match="T_W_R"):
        render_view(mosaic, "e-low", np.eye(3), None)
    with pytest.raises(ValueError, match="unknown camera"):
        render_view(mosaic, "nope", np.eye(4), None)
    with pytest.raises(ValueError, match="unit vector"):
        render_view(mosaic, "e-low", np.eye(4), [0.0, 0.0, 2.0])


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

"""One camera's frame of the plant: the order in which the scene, the LEDs and the sensor are drawn
(the jobs are in the sibling modules; the whole model in ``cabletrack.sim.render``'s docstring)."""

from __future__ import annotations

import numpy as np

from .background import background
from .leds import draw_leds, led_clutter, led_signal
from .models import LedTruth, RenderResult, SceneModel, SensorModel
from .poses import camera_of, pixel_and_focal
from .radiometry import electrons_per_radiance
from .readout import bloom_and_smear, read_out
from .structure import draw_cables, draw_receiver, draw_towers
from .sun import add_sun_glare, draw_mirror_glints, draw_sun


def render_view(plant, camera, T_W_R, sun_vector=None, *, sensor: SensorModel | None = None,
                scene: SceneModel | None = None, seed: int | None = 0, grid_px: int = 16,
                noise: bool = True, clutter_shift_px: float = 0.02) -> RenderResult:
    """Render what one camera sees of the plant.

    Parameters
    ----------
    plant : cabletrack.plant.Plant
    camera : camera name (str), plant camera entry, or CameraModel (with its pose T_C_W)
    T_W_R : (4, 4) receiver pose in W [m]
    sun_vector : (3,) unit vector toward the sun in W, or None (night: no sun, dark sky)
    sensor, scene : the radiometric models (defaults: SensorModel(), SceneModel())
    seed : seed of the noise generator (None: fresh entropy)
    grid_px : spacing of the background's ray grid [px]
    noise : False renders the expected image (no shot, read noise, hot pixels), still quantised
    clutter_shift_px : an LED is marked as on clutter when the structure under its spot would shift
        a windowed centroid by more than this [px] (or when it lies in the sun's glare)

    Returns
    -------
    RenderResult with the image (uint8 for 8 bit, uint16 otherwise) and the truth of each LED.
    """
    sensor = sensor or SensorModel()
    scene = scene or SceneModel()
    _check_sensor(sensor)
    T_W_R = np.asarray(T_W_R, float)
    if T_W_R.shape != (4, 4) or not np.all(np.isfinite(T_W_R)):
        raise ValueError(f"T_W_R must be a finite 4x4 pose, got shape {T_W_R.shape}")
    cam, pc = camera_of(plant, camera)
    s = _direct_sun(sun_vector)
    pixel, focal = pixel_and_focal(cam, pc)
    band_nm = sensor.filter_bandwidth_m * 1e9
    e_per_L = electrons_per_radiance(sensor, pixel)
    E_sun = scene.sun_spectral_irradiance_w_m2_nm * band_nm
    rng = np.random.default_rng(seed)

    # What lies behind the LEDs, back to front; the LEDs' spots go on a copy of it (clutter_layer
    # keeps the frame without them, to judge what lies under each spot).
    img = (background(cam, s, scene, grid_px, band_nm, plant.mirror.curvature_center_m[:2],
                      plant.mirror.outer_radius_m) * e_per_L).astype(np.float32)
    img, sun_uv, sun_r, sun_e_total = draw_sun(img, cam, s, e_per_L, E_sun)
    glints = draw_mirror_glints(img, plant, cam, s, scene, e_per_L, E_sun)
    draw_towers(img, plant, cam, s, scene, e_per_L, E_sun, band_nm)
    body_mask = draw_receiver(img, plant, cam, T_W_R, s, scene, e_per_L, E_sun)
    draw_cables(img, plant, cam, T_W_R, s, scene, e_per_L, E_sun)
    clutter_layer = img.copy()
    vis, visible, flux, peak = draw_leds(img, plant, cam, T_W_R, sensor, scene, focal)

    # The sun's light in the lens and the sensor, then the truth of each spot, then the read-out.
    add_sun_glare(img, clutter_layer, sun_uv, sun_e_total, sensor)
    bloom_and_smear(img, clutter_layer, sensor)
    uv = vis["uv"]
    clutter, bg_e, shift = led_clutter(clutter_layer, uv, visible, flux, sensor, scene, body_mask, glints,
                                       sun_uv, sun_r, clutter_shift_px)
    saturated, snr, well = led_signal(visible, peak, bg_e, clutter, sensor)
    out = read_out(img, sensor, rng, noise)

    truth = LedTruth(ids=plant.led_ids, uv=uv, visible=visible, hidden_by=vis["hidden_by"],
                     distance_m=vis["distance_m"], emission_angle_rad=vis["emission_angle_rad"], flux_e=flux,
                     peak_e=peak, snr=snr, saturated=saturated, clutter=clutter.astype(str),
                     clutter_shift_px=shift, well_exposed=well)
    return RenderResult(image=out, camera=cam, T_W_R=T_W_R, sun_vector=s, sun_uv=sun_uv, sun_radius_px=sun_r,
                        glints_uv=np.asarray(glints, float).reshape(-1, 2), leds=truth, sensor=sensor, scene=scene,
                        seed=seed, info={"electrons_per_radiance": e_per_L, "sun_electrons": sun_e_total})


def _check_sensor(sensor: SensorModel) -> None:
    if sensor.bit_depth not in (8, 10, 12, 14, 16):
        raise ValueError(f"sensor.bit_depth must be 8, 10, 12, 14 or 16, got {sensor.bit_depth}")
    for name in ("exposure_s", "gain", "full_well_e", "f_number", "psf_sigma_px"):
        v = getattr(sensor, name)
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"sensor.{name} must be a positive number, got {v!r}")


def _direct_sun(sun_vector):
    """The sun vector (3,) when the sun shines directly (None below the horizon or at night)."""
    if sun_vector is None:
        return None
    s = np.asarray(sun_vector, float).reshape(3)
    if abs(np.linalg.norm(s) - 1) > 1e-6:
        raise ValueError(f"sun_vector must be a unit vector, got {s.tolist()}")
    return None if s[2] <= -0.01 else s  # below the horizon: no direct sun

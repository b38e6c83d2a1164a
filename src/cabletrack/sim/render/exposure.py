"""Auto-exposure on the LED spots: what a camera's exposure control would settle to."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .leds import led_visibility
from .models import SceneModel, SensorModel
from .poses import camera_of, pixel_and_focal
from .radiometry import centred_peak_fraction, led_flux_e


def auto_exposure(plant, camera, T_W_R, *, sensor: SensorModel | None = None, scene: SceneModel | None = None,
                  target_fraction: float = 0.6, limits_s=(1e-7, 1e-3)) -> float:
    """Exposure time [s] that puts the brightest visible LED's peak at ``target_fraction`` of full well.

    camera: CameraModel or name; T_W_R: (4, 4). Clipped to ``limits_s``; the upper limit when no
    LED is visible. What a camera's auto-exposure on the LED spots would settle to.
    """
    sensor = sensor or SensorModel()
    scene = scene or SceneModel()
    cam, pc = camera_of(plant, camera)
    _, focal = pixel_and_focal(cam, pc)
    v = led_visibility(plant, cam, np.asarray(T_W_R, float), scene=scene)
    ok = v["hidden_by"] == ""
    if not ok.any():
        return float(sensor.exposure_s)
    one = replace(sensor, exposure_s=1.0)
    flux = led_flux_e(plant, one, scene, focal, v["distance_m"], np.cos(v["emission_angle_rad"]))[ok]
    core = centred_peak_fraction(sensor)
    t = target_fraction * sensor.saturation_e / (core * flux.max())
    return float(np.clip(t, *limits_s))

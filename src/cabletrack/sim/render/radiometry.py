"""Radiometry of the renderer: the camera equation for extended sources and point sources, the LEDs'
beam pattern, the peak signal-to-noise of a spot (module docstring of ``cabletrack.sim.render``).
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf

from .models import SceneModel, SensorModel

_H, _C = 6.62607015e-34, 299792458.0


def electrons_per_radiance(sensor: SensorModel, pixel_size_m: float) -> float:
    """Electrons per pixel per unit in-band radiance [e- / (W m^-2 sr^-1)] (camera equation)."""
    a_omega = np.pi * pixel_size_m ** 2 / (4.0 * sensor.f_number ** 2)
    photon = _H * _C / sensor.wavelength_m
    return a_omega * sensor.filter_transmission * sensor.quantum_efficiency * sensor.exposure_s / photon


def electrons_per_intensity(sensor: SensorModel, focal_length_m: float, distance_m) -> np.ndarray:
    """Electrons from a point source per unit intensity [e- / (W/sr)] at distance d [m]."""
    a_ap = np.pi * (focal_length_m / (2.0 * sensor.f_number)) ** 2
    photon = _H * _C / sensor.wavelength_m
    return (a_ap / np.asarray(distance_m) ** 2 * sensor.filter_transmission * sensor.quantum_efficiency
            * sensor.exposure_s / photon)


def led_flux_e(plant, sensor: SensorModel, scene: SceneModel, focal_length_m: float, distance_m, cos_emission):
    """Electrons collected from each LED (n,) [e-]: beam pattern I0 cos^m, irradiance I / d^2 on the aperture.

    focal_length_m [m]; distance_m (n,) [m]; cos_emission (n,) cosine of the emission angle [1].
    """
    m_exp = np.array([np.log(0.5) / np.log(np.cos(np.radians(l.half_angle_deg))) if l.half_angle_deg < 90 else 0.0
                      for l in plant.receiver.leds])
    intensity = scene.led_intensity_w_sr * np.clip(cos_emission, 0, 1) ** m_exp
    return intensity * electrons_per_intensity(sensor, focal_length_m, distance_m)


def centred_peak_fraction(sensor: SensorModel) -> float:
    """Share of a spot's electrons in its pixel when centred on it (core plus wing) [1]."""
    core = (1 - sensor.halo_fraction) * erf(0.5 / (np.sqrt(2) * sensor.psf_sigma_px)) ** 2
    return float(core + sensor.halo_fraction * erf(0.5 / (np.sqrt(2) * sensor.halo_sigma_px)) ** 2)


def expected_peak_snr(sensor: SensorModel, flux_e, background_e: float = 50.0):
    """Peak signal-to-noise (n,) [1] of spots of flux (n,) [e-] centred on a pixel, over a background [e-]."""
    core = centred_peak_fraction(sensor)
    peak = np.asarray(flux_e) * core
    g = sensor.electrons_per_dn
    return peak / np.sqrt(peak + background_e + sensor.read_noise_e ** 2 + g * g / 12)

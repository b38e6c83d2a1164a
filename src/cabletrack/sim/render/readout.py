"""The sensor's read-out of the collected charge: blooming and smear, then shot and read noise,
hot pixels, the black level, full-well clipping and quantisation ([1] of ``cabletrack.sim.render``)."""

from __future__ import annotations

import numpy as np

from .models import SensorModel


def bloom_and_smear(img, clutter_layer, sensor: SensorModel) -> None:
    """Charge above full well in ``img`` (H, W) [e-]: readout smear over the whole columns and
    overflow along them (blooming), in place in ``img`` and ``clutter_layer``; then clip at full well."""
    over = np.maximum(img - sensor.full_well_e, 0)
    col_excess = over.sum(axis=0)
    if np.any(col_excess > 0):
        col_charge = img.sum(axis=0) * sensor.smear_fraction
        img += col_charge[None, :].astype(np.float32)
        clutter_layer += col_charge[None, :].astype(np.float32)
        spill_px = sensor.spill_fraction * col_excess / sensor.full_well_e / 2
        for j in np.flatnonzero(spill_px >= 0.5):
            rows = np.flatnonzero(img[:, j] >= sensor.full_well_e)
            a, b = rows.min(), rows.max()
            k = int(round(spill_px[j]))
            img[max(a - k, 0):a, j] = sensor.full_well_e
            img[b + 1:b + 1 + k, j] = sensor.full_well_e
            clutter_layer[max(a - k, 0):b + 1 + k, j] = sensor.full_well_e
    np.minimum(img, sensor.full_well_e, out=img)


def read_out(img, sensor: SensorModel, rng: np.random.Generator, noise: bool) -> np.ndarray:
    """The image in DN (H, W), uint8 for 8 bit, else uint16, from the charge ``img`` [e-] (float32,
    changed in place): shot noise (Gaussian approximation of Poisson), read noise, hot pixels,
    black level, quantisation; saturated pixels read the largest code."""
    H, W = img.shape
    g = sensor.electrons_per_dn
    full = img >= np.float32(sensor.saturation_e)  # saturated pixels read the largest code
    if noise:
        img += np.sqrt(img) * rng.standard_normal(img.shape, dtype=np.float32)
        img += np.float32(sensor.read_noise_e) * rng.standard_normal(img.shape, dtype=np.float32)
    dn = img / np.float32(g) + np.float32(sensor.black_level_dn)
    if noise and sensor.hot_pixels:
        hy = rng.integers(0, H, sensor.hot_pixels)
        hx = rng.integers(0, W, sensor.hot_pixels)
        dn[hy, hx] += np.float32(sensor.hot_pixel_dn * (sensor.max_dn / 255))
    out = np.clip(np.rint(dn), 0, sensor.max_dn).astype(np.uint8 if sensor.bit_depth == 8 else np.uint16)
    out[full] = sensor.max_dn
    return out

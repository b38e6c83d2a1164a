"""Point sources in the image: a Gaussian core and a wide wing, integrated exactly over each pixel.
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf


def _pixel_gauss(centre: float, start: int, n: int, sigma: float) -> np.ndarray:
    """Integral of a unit 1-D Gaussian over pixels start..start+n-1 (pixel k spans k-0.5..k+0.5)."""
    edges = np.arange(start, start + n + 1) - 0.5
    c = 0.5 * erf((edges - centre) / (np.sqrt(2.0) * sigma))
    return np.diff(c)


def add_spot(img: np.ndarray, u: float, v: float, flux: float, sigma: float, *, halo_fraction: float = 0.0,
             halo_sigma: float = 3.0) -> float:
    """Add a pixel-integrated Gaussian spot (plus optional wide wing) to ``img`` in place.

    img: (H, W) float array [e-]; (u, v): centre [px]; flux: total [e-]; sigma: core sigma [px].
    Returns the value added to the brightest pixel [e-].
    """
    H, W = img.shape
    reach = int(np.ceil(5 * max(sigma, halo_sigma if halo_fraction > 0 else sigma))) + 1
    x0, y0 = max(int(np.floor(u)) - reach, 0), max(int(np.floor(v)) - reach, 0)
    x1, y1 = min(int(np.floor(u)) + reach + 2, W), min(int(np.floor(v)) + reach + 2, H)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    nx, ny = x1 - x0, y1 - y0
    spot = (1 - halo_fraction) * np.outer(_pixel_gauss(v, y0, ny, sigma), _pixel_gauss(u, x0, nx, sigma))
    if halo_fraction > 0:
        spot += halo_fraction * np.outer(_pixel_gauss(v, y0, ny, halo_sigma), _pixel_gauss(u, x0, nx, halo_sigma))
    spot *= flux
    img[y0:y1, x0:x1] += spot.astype(img.dtype)
    return float(spot.max())

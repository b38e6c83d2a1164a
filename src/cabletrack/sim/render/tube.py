"""A glowing cylinder in a camera's image: the bench's fluorescent tube standing in for the receiver.

The tube is a Lambertian emitter of uniform radiance over its side and its end caps, so every pixel
that sees it collects the same charge per unit solid angle (the camera equation, see
``cabletrack.sim.render``): a pixel fully covered reads ``full_pixel_e`` electrons. Each pixel is
integrated by ``supersample`` x ``supersample`` rays through the camera model (its unprojection:
the fisheye curves the tube's image), then the lens PSF (a Gaussian of ``sensor.psf_sigma_px``)
blurs it and the sensor reads it out (``readout.read_out``: shot and read noise, quantisation).

Only the tube's bounding box in the image is ray traced (the box of its projected surface points,
plus a margin for the PSF): a 1280 x 1024 frame costs the noise of the sensor and a few thousand
rays.

Occluders are opaque spheres (centre, radius) in W: a ray that meets one before the tube is dark
(a hand, a tripod leg or a cable in front of the tube).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from .models import SensorModel
from .readout import read_out

__all__ = ["Tube", "ray_tube_hits", "draw_tube", "render_tube_view"]


@dataclass(frozen=True)
class Tube:
    """A finite cylinder: centre_m (3,) in W [m], axis (3,) unit, length_m, diameter_m [m]."""

    centre_m: np.ndarray
    axis: np.ndarray
    length_m: float
    diameter_m: float

    @classmethod
    def make(cls, centre_m, axis, length_m: float, diameter_m: float) -> "Tube":
        a = np.asarray(axis, float).reshape(3)
        n = np.linalg.norm(a)
        if not (np.isfinite(n) and n > 0):
            raise ValueError(f"the tube's axis must be a non-zero vector, got {a.tolist()}")
        if not (length_m > 0 and diameter_m > 0):
            raise ValueError(f"the tube needs a positive length and diameter, got {length_m}, {diameter_m}")
        return cls(np.asarray(centre_m, float).reshape(3), a / n, float(length_m), float(diameter_m))

    @property
    def ends_m(self) -> np.ndarray:
        """(2, 3) the axis' end points, -axis end first [m]."""
        h = 0.5 * self.length_m
        return self.centre_m + np.outer([-h, h], self.axis)

    def surface_points(self, n_around: int = 24, n_along: int = 5) -> np.ndarray:
        """(n_around * n_along, 3) points on the side surface, rims included [m] (for bounding boxes)."""
        b1 = np.cross(self.axis, [1.0, 0, 0] if abs(self.axis[0]) < 0.9 else [0, 1.0, 0])
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(self.axis, b1)
        phi = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
        ring = 0.5 * self.diameter_m * (np.cos(phi)[:, None] * b1 + np.sin(phi)[:, None] * b2)
        z = np.linspace(-0.5, 0.5, n_along) * self.length_m
        return (self.centre_m + z[:, None, None] * self.axis + ring[None]).reshape(-1, 3)


def ray_tube_hits(origin, d, tube: Tube) -> np.ndarray:
    """Distance along unit rays ``d`` (n, 3) from ``origin`` (3,) to the tube's first hit [m]
    (inf where the ray misses; side or end caps; the origin is outside the tube)."""
    d = np.asarray(d, float)
    a = tube.axis
    r = 0.5 * tube.diameter_m
    h = 0.5 * tube.length_m
    w = np.asarray(origin, float) - tube.centre_m
    da, wa = d @ a, float(w @ a)
    dp = d - da[:, None] * a
    wp = w - wa * a
    A = np.sum(dp * dp, axis=1)
    B = 2 * dp @ wp
    C = float(wp @ wp) - r * r
    disc = B * B - 4 * A * C
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-B - np.sqrt(disc)) / (2 * A)
        z = wa + t_side * da
        side = (disc > 0) & (A > 0) & (t_side > 0) & (np.abs(z) <= h)
        best = np.where(side, t_side, np.inf)
        for cap in (-h, h):
            t_cap = (cap - wa) / da
            q = wp + t_cap[:, None] * dp
            on = (t_cap > 0) & (np.sum(q * q, axis=1) <= r * r)
            best = np.where(on & (t_cap < best), t_cap, best)
    return np.where(np.isfinite(best), best, np.inf)


def _ray_sphere(origin, d, centre, radius) -> np.ndarray:
    w = np.asarray(origin, float) - np.asarray(centre, float)
    b = d @ w
    c = float(w @ w) - radius * radius
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    return np.where((disc > 0) & (t > 0), t, np.inf)


def draw_tube(img: np.ndarray, cam, tube: Tube, full_pixel_e: float, *, supersample: int = 4,
              occluders=(), margin_px: int = 6) -> dict:
    """Add the tube's glow to ``img`` (H, W) [e-] in place (before the PSF; see :func:`render_tube_view`).

    cam : CameraModel with its pose; full_pixel_e : charge of a pixel fully covered by the tube [e-];
    occluders : sequence of (centre (3,) [m], radius [m]) opaque spheres in W.
    Returns the truth: bbox (x0, y0, x1, y1) [px] (None when the tube is not in view),
    covered_px (pixel area covered [px]), hidden_px (pixel area of tube hidden by occluders).
    """
    H, W = img.shape
    uv, ok = cam.project(tube.surface_points())
    ok &= np.all(np.isfinite(uv), axis=1)
    out = {"bbox": None, "covered_px": 0.0, "hidden_px": 0.0}
    if not ok.any():
        return out
    x0 = max(int(np.floor(uv[ok, 0].min())) - margin_px, 0)
    y0 = max(int(np.floor(uv[ok, 1].min())) - margin_px, 0)
    x1 = min(int(np.ceil(uv[ok, 0].max())) + margin_px + 1, W)
    y1 = min(int(np.ceil(uv[ok, 1].max())) + margin_px + 1, H)
    if x1 <= x0 or y1 <= y0:
        return out
    s = int(supersample)
    off = (np.arange(s) + 0.5) / s - 0.5
    yy, xx = np.mgrid[y0:y1, x0:x1]
    shape = (y1 - y0, x1 - x0, s, s)
    su = np.broadcast_to(xx[..., None, None] + off[None, None, None, :], shape).ravel()
    sv = np.broadcast_to(yy[..., None, None] + off[None, None, :, None], shape).ravel()
    rays_C, valid = cam.unproject(np.stack([su, sv], axis=-1))
    R = cam.T_C_W[:3, :3]
    d = np.where(valid[:, None], rays_C, 0.0) @ R  # R^T d_C: rays in W
    C = cam.centre_W
    t = np.where(valid, ray_tube_hits(C, d, tube), np.inf)
    hit = np.isfinite(t)
    seen = hit.copy()
    for centre, radius in occluders:
        seen &= ~(_ray_sphere(C, d, centre, float(radius)) < t)
    cover = seen.reshape(y1 - y0, x1 - x0, s * s).mean(axis=2)
    img[y0:y1, x0:x1] += (full_pixel_e * cover).astype(img.dtype)
    out.update(bbox=(x0, y0, x1, y1), covered_px=float(cover.sum()),
               hidden_px=float((hit & ~seen).sum() / (s * s)))
    return out


def render_tube_view(cam, tube: Tube, *, sensor: SensorModel | None = None, full_pixel_e: float | None = None,
                     background_e: float = 20.0, occluders=(), seed: int | None = 0, noise: bool = True,
                     supersample: int = 4) -> tuple[np.ndarray, dict]:
    """One camera's frame of the glowing tube in a dark room.

    Parameters
    ----------
    cam : CameraModel with its pose (any model).
    tube : the emitter.
    sensor : SensorModel (default: 8 bit, PSF sigma 0.9 px, no hot pixels).
    full_pixel_e : charge of a fully covered pixel [e-]; default 60 % of the saturation level (an
        exposure set so that the tube is bright but not clipped).
    background_e : the dark room's stray light per pixel [e-].
    occluders : opaque spheres (centre (3,) [m], radius [m]) in W.
    seed : noise seed; noise : False gives the expected (still quantised) image.

    Returns
    -------
    image (H, W) uint8/uint16 [DN], truth dict (see :func:`draw_tube`, plus the projected axis
    ends ``ends_uv`` (2, 2) [px], NaN where they do not project into the image).
    """
    sensor = sensor or SensorModel(hot_pixels=0)
    if full_pixel_e is None:
        full_pixel_e = 0.6 * sensor.saturation_e
    img = np.full((cam.height, cam.width), float(background_e), np.float32)
    layer = np.zeros_like(img)
    truth = draw_tube(layer, cam, tube, full_pixel_e, supersample=supersample, occluders=occluders)
    if truth["bbox"] is not None:
        x0, y0, x1, y1 = truth["bbox"]
        pad = int(np.ceil(4 * sensor.psf_sigma_px))
        ya, yb, xa, xb = max(y0 - pad, 0), min(y1 + pad, cam.height), max(x0 - pad, 0), min(x1 + pad, cam.width)
        img[ya:yb, xa:xb] += gaussian_filter(layer[ya:yb, xa:xb], sensor.psf_sigma_px, mode="constant")
    uv, ok = cam.project(tube.ends_m, within_image=True)
    truth["ends_uv"] = np.where(ok[:, None], uv, np.nan)
    return read_out(img, sensor, np.random.default_rng(seed), noise), truth

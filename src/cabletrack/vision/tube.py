"""The image of a glowing cylinder (the bench's fluorescent tube): its centre line and its ends, as rays.

Why rays, and why the centre line is exact: the reflection through the plane Pi that holds the
camera centre and the tube's axis maps the tube onto itself, so the set of rays that see the tube
is symmetric about Pi whatever the lens. Weighting each pixel by its signal makes the weighted rays
symmetric too (the signal is the covered solid angle), so the
weighted mean ray of a thin slice across the tube lies in Pi: the slice centroids are rays of the
plane that contains the axis, with no model of the tube's width, its perspective or the fisheye's
curvature (the image of the centre line is a curve; its rays are a great circle).

Method (one camera):

1. threshold the frame halfway between the dark background (median) and the tube's plateau (a
   high percentile), keep the connected regions of at least ``min_pixels`` (an occluder may cut
   the tube in two), dilate them to include the blurred edges;
2. unproject those pixels (``n_sub`` x ``n_sub`` sub-samples each) to unit rays, weights = signal
   above the background (a pixel's signal is the radiance times the solid angle it covers); the plane
   of the rays (smallest eigenvector of their weighted scatter) and the direction along the tube;
3. slice the rays along the tube every ``slice_px`` pixels; keep the slices whose weight is at
   least ``keep_fraction`` of the median (the cut ends and the partly occluded slices fall out) and
   whose centroid lies within 4 robust sigmas of the plane fitted to the centroids; refit;
4. the ends: march along the plane's great circle beyond the last kept slices, sampling the
   image (bilinear) until the signal falls through half the plateau; the crossing (linear
   interpolation) is the end ray. An end is "not seen" when the march leaves the image or the
   lens' field first, or when the glow comes back further on (an occluder cut the tube). The end
   ray is the extreme corner of the tube's section by Pi (a rim point, not the axis end:
   ``cabletrack.pose.cylinder`` models which corner).

Sigmas: a centre-line ray's sigma (perpendicular to Pi) is the rms of the centroids about the
plane (at least ``floor_px``), with a systematic part ``bias_px`` that does not average out; an
end's sigma along the line is the noise over the profile's slope
at the crossing (at least ``end_floor_px``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

__all__ = ["TubeImage", "detect_tube"]


@dataclass
class TubeImage:
    """The tube in one camera's frame.

    camera : camera name. seen : whether a centre line was measured; reason : why not ('' if seen).
    centre_rays_C : (k, 3) unit rays in C of the centre-line slices; centre_uv : (k, 2) their pixels
    [px]; sigma_rad : (k,) standard deviation of each ray perpendicular to its plane [rad].
    plane_normal_C : (3,) unit normal of the plane of the rays (camera centre and axis) in C.
    end_rays_C : (2, 3) the end rays (NaN where not seen), in the order of the centre line's slices
    (first, last); end_uv : (2, 2) [px]; end_seen : (2,) bool; end_reason : (2,) str;
    sigma_end_rad : (2,) [rad] along the line. n_pixels : pixels of the region; width_px : median
    slice width (2 x weighted rms) [px]; info : how it went.
    """

    camera: str
    seen: bool
    reason: str = ""
    centre_rays_C: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    centre_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    sigma_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    plane_normal_C: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    end_rays_C: np.ndarray = field(default_factory=lambda: np.full((2, 3), np.nan))
    end_uv: np.ndarray = field(default_factory=lambda: np.full((2, 2), np.nan))
    end_seen: np.ndarray = field(default_factory=lambda: np.zeros(2, bool))
    end_reason: np.ndarray = field(default_factory=lambda: np.array(["not measured"] * 2, dtype=object))
    sigma_end_rad: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    n_pixels: int = 0
    width_px: float = float("nan")
    info: dict = field(default_factory=dict)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def detect_tube(image, camera, *, min_pixels: int = 30, slice_px: float = 3.0, keep_fraction: float = 0.8,
                floor_px: float = 0.02, bias_px: float = 0.01, end_floor_px: float = 0.15, min_slices: int = 4,
                n_sub: int = 5) -> TubeImage:
    """Measure the tube's centre line and ends in one frame (module docstring).

    Parameters
    ----------
    image : (H, W) frame [DN] (any integer or float type).
    camera : CameraModel of the frame (its intrinsics; the pose is not used).
    min_pixels : least pixels of a bright region [px].
    slice_px : slice length along the tube [px]. keep_fraction : least slice weight over the median.
    floor_px : least sigma of a centre-line ray [px] (the slices' sampling).
    bias_px : a systematic offset of the whole centre line that averaging over slices does not
        reduce [px] (about 0.01 px on the bench's noiseless renders): each slice's sigma
        is sqrt(scatter^2 + k bias^2) over k slices, so that the line's offset is never known better.
    end_floor_px : least sigma of an end along the line [px] (the blurred rim is curved: its
        half-signal point is not exactly the corner; 0.15 px covers it on the bench's renders).
    min_slices : fewest kept slices for a centre line.
    n_sub : each pixel is cut into n_sub x n_sub sub-samples (rays) for the slicing.

    Returns
    -------
    TubeImage (``seen`` False with its reason when no tube is measured: nothing bright, too small,
    too few slices).
    """
    img = np.asarray(image, float)
    if img.ndim != 2 or img.shape != (camera.height, camera.width):
        raise ValueError(f"detect_tube: the frame of camera {camera.name!r} must be {camera.height} x "
                         f"{camera.width}, got shape {img.shape}")
    name = camera.name
    bg = float(np.median(img[::4, ::4]))
    noise = max(1.4826 * float(np.median(np.abs(img[::4, ::4] - bg))), 0.5)
    peak = float(np.percentile(img, 99.99)) if img.size > 20000 else float(img.max())
    if peak - bg < 20 * noise:
        return TubeImage(name, False, f"no bright region (peak {peak - bg:.1f} DN above the background, "
                                      f"noise {noise:.2f} DN)")
    lab, n = ndimage.label(img > bg + 0.5 * (peak - bg))
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    sizes[0] = 0
    big = np.flatnonzero(sizes >= min_pixels)
    if len(big) == 0:
        return TubeImage(name, False, f"the brightest region has {int(sizes.max())} pixels, fewer than {min_pixels}")
    core = np.isin(lab, big)
    region = ndimage.binary_dilation(core, iterations=3) & (img > bg + 3 * noise)
    # the plateau: the core's bright pixels (not the blurred edge)
    plateau = float(np.percentile(img[core], 75)) - bg
    v, u = np.nonzero(region)
    sig_dn = np.clip(img[v, u] - bg, 0, None)
    # every pixel as n_sub x n_sub sub-samples of its signal: a slice then cuts pixels by area,
    # not whole (whole pixels give the slices a staircase that shifts their centroids)
    off = (np.arange(n_sub) + 0.5) / n_sub - 0.5
    ox, oy = np.meshgrid(off, off)
    uv = (np.stack([u, v], axis=1)[:, None, :] + np.stack([ox.ravel(), oy.ravel()], axis=1)[None]).reshape(-1, 2)
    # a pixel's signal is already the tube's radiance times the solid angle it covers: the weight
    w = np.repeat(sig_dn / n_sub ** 2, n_sub ** 2)
    rays, ok = camera.unproject(uv)
    rays, uv, w = rays[ok], uv[ok], w[ok]
    c0 = uv[np.argmax(w)]
    r2, _ = camera.unproject(np.array([c0 - [0.5, 0], c0 + [0.5, 0], c0 - [0, 0.5], c0 + [0, 0.5]]))
    pix_rad = float(np.sqrt(np.linalg.norm(np.cross(r2[1] - r2[0], r2[3] - r2[2]))))  # a pixel's angle [rad]

    M = (rays * w[:, None]).T @ rays
    evals, evecs = np.linalg.eigh(M)
    nrm = evecs[:, 0]
    info = {"background_dn": bg, "noise_dn": noise, "plateau_dn": plateau, "pixel_rad": pix_rad, "regions": int(len(big))}
    for _ in range(3):
        m = _unit((w[:, None] * rays).sum(0))
        m = _unit(m - (m @ nrm) * nrm)
        e2 = np.cross(nrm, m)
        s = np.arctan2(rays @ e2, rays @ m)
        step = slice_px * pix_rad
        k = np.floor((s - s.min()) / step).astype(int)
        nb = int(k.max()) + 1
        W = np.bincount(k, w, nb)
        Sx = np.stack([np.bincount(k, w * rays[:, j], nb) for j in range(3)], axis=1)
        t = np.arcsin(np.clip(rays @ nrm, -1, 1))
        tm = np.bincount(k, w * t, nb) / np.where(W > 0, W, 1)
        t2 = np.bincount(k, w * t * t, nb) / np.where(W > 0, W, 1)
        width = 2 * np.sqrt(np.clip(t2 - tm * tm, 0, None)) / pix_rad
        med = np.median(W[W > 0])
        keep = W >= keep_fraction * med
        # the first and last slices of every run are cut by an end or an occluder
        edge = keep & ~(np.r_[False, keep[:-1]] & np.r_[keep[1:], False])
        keep &= ~edge
        if keep.sum() < min_slices:
            return TubeImage(name, False, f"only {int(keep.sum())} full slices along the tube (need {min_slices})",
                             n_pixels=int(core.sum()), info=info)
        cen = _unit(Sx[keep])
        # robust plane through the camera centre and the centroids
        for _ in range(2):
            Mc = (cen * W[keep, None]).T @ cen
            nrm_new = np.linalg.eigh(Mc)[1][:, 0]
            if nrm_new @ nrm < 0:
                nrm_new = -nrm_new
            res = cen @ nrm_new
            sig = 1.4826 * np.median(np.abs(res - np.median(res))) + 1e-12
            good = np.abs(res) <= max(4 * sig, 0.5 * floor_px * pix_rad)
            if good.all():
                break
            kidx = np.flatnonzero(keep)
            keep[kidx[~good]] = False
            cen = cen[good]
        nrm = nrm_new
    res = cen @ nrm
    dof = max(len(cen) - 2, 1)
    sig_rad = max(float(np.sqrt(np.sum(res ** 2) / dof)), floor_px * pix_rad)
    sig_rad = float(np.hypot(sig_rad, np.sqrt(len(cen)) * bias_px * pix_rad))
    cuv, _ = camera.project_camera(cen)
    # the ends: march beyond the kept slices along the plane's great circle
    m = _unit(m - (m @ nrm) * nrm)
    e2 = np.cross(nrm, m)
    kept_s = s_of(cen, m, e2)
    ends = [_march_end(img, camera, m, e2, kept_s.min(), -1, pix_rad, bg, plateau, noise),
            _march_end(img, camera, m, e2, kept_s.max(), +1, pix_rad, bg, plateau, noise)]
    order = np.argsort(kept_s)
    out = TubeImage(name, True, "", cen[order], cuv[order], np.full(len(cen), sig_rad), nrm,
                    n_pixels=int(core.sum()), width_px=float(np.median(width[keep])), info=info)
    for j, (ray, euv, reason, sd) in enumerate(ends):
        out.end_rays_C[j] = ray
        out.end_uv[j] = euv
        out.end_seen[j] = reason == ""
        out.end_reason[j] = reason
        out.sigma_end_rad[j] = max(sd, end_floor_px * pix_rad) if reason == "" else np.nan
    info.update(slices=int(len(cen)), sigma_px=sig_rad / pix_rad)
    return out


def s_of(rays, m, e2):
    """Angle of rays (k, 3) along the tube's great circle from the mean ray m toward e2 [rad]."""
    return np.arctan2(rays @ e2, rays @ m)


def _bilinear(img, uv):
    H, W = img.shape
    x, y = uv[:, 0], uv[:, 1]
    inside = (x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)
    x0 = np.clip(np.floor(x).astype(int), 0, W - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, H - 2)
    fx, fy = np.clip(x - x0, 0, 1), np.clip(y - y0, 0, 1)
    val = (img[y0, x0] * (1 - fx) * (1 - fy) + img[y0, x0 + 1] * fx * (1 - fy)
           + img[y0 + 1, x0] * (1 - fx) * fy + img[y0 + 1, x0 + 1] * fx * fy)
    return np.where(inside, val, np.nan)


def _march_end(img, camera, m, e2, s_start, sign, pix_rad, bg, plateau, noise, border_px: float = 2.0):
    """Where the signal along the great circle (cos s m + sin s e2) falls through half the plateau,
    beyond s_start in direction sign: (ray (3,), uv (2,), reason, sigma along [rad])."""
    ds = 0.1 * pix_rad
    s = s_start + sign * ds * np.arange(0, 400)
    rays = np.cos(s)[:, None] * m + np.sin(s)[:, None] * e2
    uv, ok = camera.project_camera(rays)
    H, W = img.shape
    inside = ok & (uv[:, 0] >= border_px) & (uv[:, 0] <= W - 1 - border_px) & (uv[:, 1] >= border_px) \
        & (uv[:, 1] <= H - 1 - border_px)
    val = _bilinear(img, np.where(inside[:, None], uv, 0.0)) - bg
    below = np.flatnonzero(val < 0.5 * plateau)
    first_out = np.flatnonzero(~inside)
    nan3, nan2 = np.full(3, np.nan), np.full(2, np.nan)
    if len(below) == 0 or (len(first_out) and first_out[0] <= below[0]):
        why = "outside the image or the lens' field" if len(first_out) else "the signal does not fall off"
        return nan3, nan2, why, np.nan
    i = int(below[0])
    if i == 0:
        return nan3, nan2, "no plateau before the end", np.nan
    if np.any(val[i:][inside[i:]] > 0.5 * plateau):  # the glow comes back: an occluder, not the end
        return nan3, nan2, "cut by something in front of the tube (the glow continues beyond)", np.nan
    a, b = val[i - 1], val[i]
    f = (a - 0.5 * plateau) / (a - b)
    se = s[i - 1] + f * (s[i] - s[i - 1])
    ray = np.cos(se) * m + np.sin(se) * e2
    euv = camera.project_camera(ray[None])[0][0]
    slope = abs(a - b) / ds  # [DN/rad]
    return ray, euv, "", float(np.sqrt(2) * noise / max(slope, 1e-12))

"""NIR LED detection: frame -> blobs (sub-pixel centroid, uncertainty, peak, area, saturation).

Pipeline (one frame, 8, 12 or 16 bit):

1. Background and noise: medians and clipped mean absolute deviations of blocks of
   ``block_px`` x ``block_px`` pixels (sampled on a sparse grid for speed), interpolated bilinearly
   over the frame. Robust to the spots themselves (they cover a tiny fraction of a block) and it
   follows the slow gradients of sky, mirror field and bloom.
2. Threshold: ``background + max(threshold_sigma * noise, min_contrast_dn)``; 8-connected
   components of the pixels above it (OpenCV ``connectedComponentsWithStats``).
3. Cheap rejections on the component statistics (vectorised): single pixels (hot pixels or noise),
   components larger than ``max_area_px`` or with more than ``max_saturated_px`` saturated pixels
   (the sun, its bloom and column smear, glints of the sun on mirror facets), long bounding boxes.
4. For each survivor: the local background and noise come from a ring 2 to 4 px around the component
   (median and mean absolute deviation);
   the centroid is intensity weighted with weights ``max(I - b - f * peak, 0)`` (``f = peak_fraction``,
   0.1) over the component dilated by ``pad_px`` pixels. Subtracting a tenth of the peak removes the
   pull of faint structure next to the spot (the lit receiver body, a cable) at a small cost in
   noise; for a symmetric spot it is unbiased. Then second moments (elongation rejects glints and
   smear lines, width rejects defocused glints), a hot-pixel test (peak much brighter than its neighbours), and the centroid's
   standard deviation from the pixel noise (read + shot noise) propagated through the centroid.
   Candidates within a margin of a sun-sized saturated component are rejected as bloom, and those
   whose background ring holds bright structure (a fragment of a glint line; a neighbouring compact
   candidate such as another LED does not count) are rejected too.

The centroid and its variance: with weights ``w_i`` (DN) over the pixels i of the window,
``x = sum(w_i x_i) / F``, ``F = sum w_i``, and to first order
``var(x) = sum((x_i - x)^2 var(I_i)) / F^2`` over the pixels with w_i > 0, with
``var(I_i) = sigma_b^2 + max(I_i - b, 0) / g``
(``g`` electrons per DN): first-order error propagation through the ratio. The systematic errors of
the windowed centroid (sampling, truncation) are discussed by B. F. Alexander and K. C. Ng,
"Elimination of systematic error in subpixel accuracy centroid estimation", Optical Engineering 30(9),
1320-1331, 1991 (thresholded centroids among them); tests/vision measures the total error on
rendered frames (about 0.02 px RMS per axis for well-exposed spots of PSF sigma 0.9 px).

Region-of-interest mode (tracking): only square windows around predicted positions are read; the
background of a window is its own median and MAD.

Frames are arrays; pixel coordinates follow docs/conventions.md (origin at the centre of the
top-left pixel, x right, y down). Library code: no printing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields

import cv2
import numpy as np

log = logging.getLogger(__name__)

_QUANT_SIGMA = 1 / np.sqrt(12)  # the noise of rounding to integers: the floor of any estimate [DN]

REASONS = ("too_small", "hot_pixel", "low_contrast", "touches_structure", "unmeasured", "extended", "saturated_extended", "near_sun", "elongated", "too_wide",
           "roi_edge")


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of the LED detector (all keyword, validated by :func:`detect_leds`).

    threshold_sigma: detection threshold above the background, in noise standard deviations [1].
    min_contrast_dn: least threshold above the background, in 8-bit DN (scaled by max DN / 255 for
        deeper frames) [DN]; guards quantised, nearly noiseless frames.
    min_peak_sigma: least peak above the local background ring (2 to 5 px around the component), in
        noise sigmas [1]; at least twice the minimum contrast. Rejects fragments of extended
        structures (the lit receiver body, bloom edges) that cross the block threshold.
    block_px: side of the background blocks [px]; a spot must be much smaller than a block.
    sample_step_px: the background statistics use every n-th pixel in each direction [px].
    min_area_px: fewest pixels above threshold for a blob [px]; smaller components are rejected.
    max_area_px: most pixels above threshold for an LED [px] (larger: sun, bloom, body, glint).
    max_saturated_px: most saturated pixels of an LED [px] (more: the sun or a glint of it).
    max_elongation: largest ratio of the principal standard deviations of a blob [1].
    max_width_px: largest principal standard deviation of a blob [px].
    hot_pixel_ratio: a blob whose brightest neighbour (above background) is below this fraction of
        its peak (above background) is a hot pixel [1]; a real spot (PSF sigma >= 0.7 px) has >= 0.36.
    sun_margin: blobs closer to a saturated extended component than this many times its equivalent
        radius (plus its radius) are rejected as bloom [1].
    pad_px: dilation of the component for the centroid window [px].
    peak_fraction: fraction of the peak (above background) subtracted from the weights [1].
    adjacent_fraction: a blob whose background ring holds a pixel above the detection threshold and
        above this fraction of its peak touches a brighter structure (the end of a glint line cut by
        a cable, a fragment of bloom) and is rejected [1].
    electrons_per_dn: sensor conversion gain for the shot-noise term [e-/DN]; None: full_well_e / max DN.
    full_well_e: full-well capacity used when electrons_per_dn is None [e-].
    max_candidates: most compact components measured per labelled region (the whole frame when it
        is densely lit), the largest first; the rest are rejected as ``unmeasured`` (a frame full
        of spots is not an NIR LED scene) [1].
    centroid_floor_px: systematic floor added in quadrature to each centroid sigma [px] (pixel
        response non-uniformity and sampling bias of the windowed centroid; 0.008 px is the bias
        measured on noiseless pixel-integrated Gaussian spots of sigma 0.9 to 1.2 px).
    """

    threshold_sigma: float = 5.0
    min_contrast_dn: float = 3.0
    min_peak_sigma: float = 8.0
    block_px: int = 32
    sample_step_px: int = 2
    min_area_px: int = 2
    max_area_px: int = 400
    max_saturated_px: int = 25
    max_elongation: float = 2.0
    max_width_px: float = 5.0
    hot_pixel_ratio: float = 0.2
    sun_margin: float = 1.0
    pad_px: int = 1
    adjacent_fraction: float = 0.3
    peak_fraction: float = 0.1
    electrons_per_dn: float | None = None
    full_well_e: float = 10000.0
    centroid_floor_px: float = 0.008
    max_candidates: int = 2000

    def validated(self) -> "DetectorConfig":
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"DetectorConfig.{f.name} must be a finite non-negative number, got {v!r}")
        if self.block_px < 8 or self.sample_step_px < 1 or self.sample_step_px > self.block_px // 4:
            raise ValueError(f"DetectorConfig.block_px must be >= 8 and sample_step_px in [1, block_px/4], got "
                             f"{self.block_px}, {self.sample_step_px}")
        if self.min_area_px < 1 or self.max_area_px < self.min_area_px:
            raise ValueError(f"DetectorConfig needs 1 <= min_area_px <= max_area_px, got {self.min_area_px}, "
                             f"{self.max_area_px}")
        return self


@dataclass(frozen=True)
class DetectionInfo:
    """How a frame was processed: mode ('full' or 'roi'), bit depth, saturation level [DN], median
    background and noise [DN], number of components above threshold, and the rejection counts."""

    mode: str
    bit_depth: int
    saturation_dn: int
    background_dn: float
    noise_dn: float
    n_components: int
    rejected_counts: dict = field(default_factory=dict)
    warnings: tuple = ()  # what the caller should know (a bit depth inferred from the values...)


@dataclass(frozen=True)
class Detections:
    """LED blobs of one frame (arrays over n blobs) and the rejected components.

    x, y: (n,) sub-pixel centroids [px]; sigma_px: (n,) centroid standard deviation per axis [px];
    peak: (n,) brightest pixel minus background [DN]; flux: (n,) sum above background [DN];
    area: (n,) pixels above threshold [px]; saturated: (n,) any pixel at the saturation level;
    snr: (n,) flux over its noise [1]; width_px: (n,) RMS radius sqrt((l1 + l2) / 2) of the spot [px];
    elongation: (n,) ratio of principal standard deviations [1].
    rejected_x, rejected_y: (m,) component centres [px]; rejected_area: (m,) [px];
    rejected_reason: (m,) one of REASONS.
    """

    x: np.ndarray
    y: np.ndarray
    sigma_px: np.ndarray
    peak: np.ndarray
    flux: np.ndarray
    area: np.ndarray
    saturated: np.ndarray
    snr: np.ndarray
    width_px: np.ndarray
    elongation: np.ndarray
    rejected_x: np.ndarray
    rejected_y: np.ndarray
    rejected_area: np.ndarray
    rejected_reason: np.ndarray
    info: DetectionInfo

    def __len__(self) -> int:
        return len(self.x)

    @property
    def xy(self) -> np.ndarray:
        """(n, 2) centroids [px]."""
        return np.stack([self.x, self.y], axis=-1)

    def to_records(self) -> list[dict]:
        """One dict per blob (x, y, sigma_px, peak, flux, area, saturated, snr, width_px, elongation)."""
        keys = ("x", "y", "sigma_px", "peak", "flux", "area", "saturated", "snr", "width_px", "elongation")
        cols = [getattr(self, k) for k in keys]
        return [{k: (bool(c[i]) if k == "saturated" else int(c[i]) if k == "area" else float(c[i]))
                 for k, c in zip(keys, cols)} for i in range(len(self))]


_BLOB_KEYS = ("x", "y", "sigma_px", "peak", "flux", "area", "saturated", "snr", "width_px", "elongation")


def _empty(info: DetectionInfo, rejected=None) -> Detections:
    rej = rejected or ([], [], [], [])
    return Detections(**{k: np.zeros(0, dtype=bool if k == "saturated" else int if k == "area" else float)
                         for k in _BLOB_KEYS},
                      rejected_x=np.asarray(rej[0], float), rejected_y=np.asarray(rej[1], float),
                      rejected_area=np.asarray(rej[2], int), rejected_reason=np.asarray(rej[3], dtype=str),
                      info=info)


def infer_bit_depth(img: np.ndarray) -> tuple[np.ndarray, int, str | None]:
    """The real bit depth of a raw frame from its values: (frame, bits, note or None).

    uint8 is 8 bit. For uint16: values all multiples of 256 are 8-bit data shifted left (returned shifted
    back, as uint8); multiples of 16 above 4095, 12-bit data shifted left (shifted back); a maximum of 255
    or less, 8-bit data in a 16-bit file (as uint8); otherwise 12 bit if the maximum fits, else 16. A
    note says which guess was made (8-bit data in a 16-bit PNG read as 12 bit loses most LEDs: the
    contrast floor is scaled by the saturation level).
    """
    if img.dtype == np.uint8:
        return img, 8, None
    vmax = int(img.max())
    if vmax > 0 and not np.any(img & 0xFF):
        return (img >> 8).astype(np.uint8), 8, ("16-bit frame whose values are all multiples of 256: read as "
                                                "8-bit data shifted left (give the bit depth to override)")
    if vmax > 4095 and not np.any(img & 0xF):
        return img >> 4, 12, ("16-bit frame whose values are all multiples of 16: read as 12-bit data shifted "
                              "left (give the bit depth to override)")
    if vmax <= 255:
        return img.astype(np.uint8), 8, ("16-bit frame whose values all fit in 8 bits (max "
                                         f"{vmax}): read as 8-bit data (give the bit depth to override)")
    return img, (12 if vmax <= 4095 else 16), None


def _with_bit_depth(img: np.ndarray, bit_depth: int | None) -> tuple[np.ndarray, int, str | None]:
    if bit_depth is None:
        return infer_bit_depth(img)
    return img, bit_depth, None


def check_frame(image, *, expected_shape=None, bit_depth: int | None = None) -> tuple[np.ndarray, int]:
    """Validate a frame; returns the 2-D array and its bit depth.

    image: (H, W) uint8 or uint16 array (a (H, W, 1) array is accepted). expected_shape: (H, W) the
    camera's size, checked when given. bit_depth: 8, 10, 12, 14 or 16; default 8 for uint8, and for
    uint16 inferred from the values (see :func:`infer_bit_depth`: 8-bit data saved in a 16-bit file is
    returned as the uint8 frame it is).

    Raises ValueError naming what is wrong (not an array, wrong type, wrong shape or size, empty,
    values above the bit depth).
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(f"frame must be a numpy array, got {type(image).__name__}")
    img = image[..., 0] if image.ndim == 3 and image.shape[2] == 1 else image
    if img.ndim != 2:
        raise ValueError(f"frame must be a 2-D (H, W) grey image, got shape {image.shape}")
    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"frame must be uint8 or uint16 (raw sensor values), got dtype {img.dtype}")
    h, w = img.shape
    if h < 16 or w < 16:
        raise ValueError(f"frame is too small ({w} x {h} px); expected at least 16 x 16")
    if expected_shape is not None and tuple(expected_shape) != (h, w):
        raise ValueError(f"frame is {w} x {h} px (W x H), but the camera's images are "
                         f"{expected_shape[1]} x {expected_shape[0]}")
    img, bit_depth, _ = _with_bit_depth(img, bit_depth)
    vmax = int(img.max())
    if bit_depth not in (8, 10, 12, 14, 16) or (img.dtype == np.uint8 and bit_depth != 8):
        raise ValueError(f"bit_depth must be 8 for uint8 frames or 10, 12, 14, 16 for uint16, got {bit_depth}")
    if vmax > 2 ** bit_depth - 1:
        raise ValueError(f"frame has values up to {vmax}, above the {bit_depth}-bit range (corrupt frame or "
                         f"wrong bit_depth)")
    return np.ascontiguousarray(img), bit_depth


def background_map(img: np.ndarray, block_px: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Block medians and MAD-based noise of a frame.

    img: (H, W) frame. Returns (bg, noise), each (ceil(H/block), ceil(W/block)) float32 [DN]; block
    (i, j) covers rows i*block .. (i+1)*block-1. noise: Gaussian-equivalent sigma from the mean
    absolute deviation of the pixels within 4 MAD-sigmas of the median.
    """
    h, w = img.shape
    nby, nbx = -(-h // block_px), -(-w // block_px)
    sub = img[::step, ::step]
    bs = block_px // step
    ph, pw = nby * bs - sub.shape[0], nbx * bs - sub.shape[1]
    if ph or pw:
        sub = np.pad(sub, ((0, max(ph, 0)), (0, max(pw, 0))), mode="edge")[:nby * bs, :nbx * bs]
    blocks = sub.reshape(nby, bs, nbx, bs).transpose(0, 2, 1, 3).reshape(nby, nbx, bs * bs)
    med = np.median(blocks, axis=-1).astype(np.float32)
    dev = np.abs(blocks.astype(np.float32) - med[..., None])
    mad = np.median(dev, axis=-1)
    # Mean absolute deviation of the pixels within 4 robust sigmas (E|x - mu| = sigma sqrt(2/pi) for
    # a Gaussian): unlike the MAD it is not stuck on integers for quantised low-noise frames.
    clip = 4.0 * np.maximum(1.4826 * mad, 1.0)
    keep = dev <= clip[..., None]
    mean_dev = (dev * keep).sum(axis=-1) / np.maximum(keep.sum(axis=-1), 1)
    return med, (mean_dev / np.sqrt(2 / np.pi)).astype(np.float32)


def _upsample(small: np.ndarray, block_px: int, shape) -> np.ndarray:
    """Bilinear interpolation of a block map (values at block centres) to the full frame."""
    nby, nbx = small.shape
    full = cv2.resize(small, (nbx * block_px, nby * block_px), interpolation=cv2.INTER_LINEAR)
    return full[:shape[0], :shape[1]]


def _sample_bilinear(small: np.ndarray, block_px: int, x: float, y: float) -> float:
    gx = np.clip((x + 0.5) / block_px - 0.5, 0, small.shape[1] - 1)
    gy = np.clip((y + 0.5) / block_px - 0.5, 0, small.shape[0] - 1)
    x0, y0 = int(gx), int(gy)
    x1, y1 = min(x0 + 1, small.shape[1] - 1), min(y0 + 1, small.shape[0] - 1)
    fx, fy = gx - x0, gy - y0
    return float((small[y0, x0] * (1 - fx) + small[y0, x1] * fx) * (1 - fy)
                 + (small[y1, x0] * (1 - fx) + small[y1, x1] * fx) * fy)


def _clusters(mask: np.ndarray, block: int, margin: int):
    """Split a sparse mask into independent crops: yields ((x0, y0, x1, y1), crop_mask).

    The blocks of ``block`` px holding mask pixels are grouped into 8-connected clusters; a
    connected component of the mask never spans two clusters, so labelling each cluster's crop
    (padded by ``margin`` px of image for the background rings, the other clusters masked out) gives
    the same components as labelling the whole frame, at a cost proportional to the lit area.
    """
    H, W = mask.shape
    pts = cv2.findNonZero(mask)
    if pts is None:
        return
    pts = pts.reshape(-1, 2)
    nby, nbx = -(-H // block), -(-W // block)
    if len(pts) > 0.05 * H * W:  # not sparse: one crop, the whole frame
        yield (0, 0, W, H), mask
        return
    grid = np.zeros((nby, nbx), np.uint8)
    grid[pts[:, 1] // block, pts[:, 0] // block] = 1
    n, glab, gstats, _ = cv2.connectedComponentsWithStats(grid, connectivity=8, ltype=cv2.CV_32S)
    for k in range(1, n):
        bx, by, bw, bh = gstats[k, :4]
        x0, y0 = max(bx * block - margin, 0), max(by * block - margin, 0)
        x1, y1 = min((bx + bw) * block + margin, W), min((by + bh) * block + margin, H)
        sub = mask[y0:y1, x0:x1]
        # Keep only this cluster's blocks (a bounding box may overlap another cluster).
        gl = glab[by:by + bh, bx:bx + bw] == k
        if not gl.all() or n > 2:
            own = np.kron(gl, np.ones((block, block), bool))
            full_own = np.zeros(sub.shape, bool)
            oy, ox = by * block - y0, bx * block - x0
            hh = min(own.shape[0], sub.shape[0] - oy)
            ww = min(own.shape[1], sub.shape[1] - ox)
            full_own[oy:oy + hh, ox:ox + ww] = own[:hh, :ww]
            sub = np.where(full_own, sub, 0).astype(np.uint8)
        yield (x0, y0, x1, y1), np.ascontiguousarray(sub)


def _components(img, thr_full):
    mask = cv2.compare(img, thr_full, cv2.CMP_GT)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
    return n, labels, stats, cents


def _measure(img, labels, stats, cents, bg_of, noise_of, sat, cfg: DetectorConfig, g_dn, min_contrast,
             offset=(0, 0), roi_shape=None):
    """Measure and filter the components of one (sub)frame. Returns blob rows and rejected rows."""
    n = stats.shape[0]
    blobs, rejected = [], []
    if n <= 1:
        return blobs, rejected
    area = stats[1:, cv2.CC_STAT_AREA]
    left, top = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
    bw, bh = stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT]
    ox, oy = offset
    H, W = img.shape

    # Saturated pixels per component (only components that touch saturation are counted).
    sat_counts = np.zeros(n, dtype=np.int64)
    sat_mask = img >= sat
    if sat_mask.any():
        sat_counts = np.bincount(labels[sat_mask], minlength=n)
    sat_counts = sat_counts[1:]

    big = (area > cfg.max_area_px) | (sat_counts > cfg.max_saturated_px)
    suns = []  # (cx, cy, radius) of saturated extended components, for the bloom margin
    for k in np.flatnonzero(big):
        cx, cy = cents[k + 1]
        reason = "saturated_extended" if sat_counts[k] > cfg.max_saturated_px else "extended"
        if sat_counts[k] > cfg.max_saturated_px:
            suns.append((cx, cy, np.sqrt(max(sat_counts[k], area[k]) / np.pi)))
        rejected.append((cx + ox, cy + oy, int(area[k]), reason))
    small = ~big & (area < cfg.min_area_px)
    for k in np.flatnonzero(small):
        cx, cy = cents[k + 1]
        peak = float(img[int(round(cy)), int(round(cx))]) - bg_of(cx, cy)
        reason = "hot_pixel" if peak > 2 * cfg.threshold_sigma * noise_of(cx, cy) else "too_small"
        rejected.append((cx + ox, cy + oy, int(area[k]), reason))
    long_box = ~big & ~small & (np.maximum(bw, bh) > 3 * cfg.max_elongation * np.minimum(bw, bh) + 2)
    for k in np.flatnonzero(long_box):
        rejected.append((cents[k + 1][0] + ox, cents[k + 1][1] + oy, int(area[k]), "elongated"))

    suns = np.asarray(suns, dtype=float).reshape(-1, 3)
    compact_label = np.zeros(n, dtype=bool)
    compact_label[1:] = ~big & ~small & ~long_box
    pad = cfg.pad_px
    kernel = np.ones((2 * pad + 1, 2 * pad + 1), np.uint8)
    ring_kernel = np.ones((2 * pad + 7, 2 * pad + 7), np.uint8)
    cand = np.flatnonzero(~big & ~small & ~long_box)
    if len(cand) > cfg.max_candidates:  # a frame that is not an NIR LED scene: bound the work
        keep = cand[np.argsort(-area[cand], kind="stable")[:cfg.max_candidates]]
        for k in np.setdiff1d(cand, keep):
            rejected.append((cents[k + 1][0] + ox, cents[k + 1][1] + oy, int(area[k]), "unmeasured"))
        cand = np.sort(keep)
    for k in cand:
        lab = k + 1
        x0, y0 = max(left[k] - pad, 0), max(top[k] - pad, 0)
        x1, y1 = min(left[k] + bw[k] + pad, W), min(top[k] + bh[k] + pad, H)
        cx0, cy0 = cents[lab]
        if roi_shape is not None and ((left[k] == 0 and ox > 0) or (top[k] == 0 and oy > 0)
                                      or (left[k] + bw[k] == W and ox + W < roi_shape[0])
                                      or (top[k] + bh[k] == H and oy + H < roi_shape[1])):
            rejected.append((cx0 + ox, cy0 + oy, int(area[k]), "roi_edge"))
            continue
        if len(suns):
            d = np.hypot(suns[:, 0] - cx0, suns[:, 1] - cy0)
            if np.any(d < suns[:, 2] * (1 + cfg.sun_margin)):
                rejected.append((cx0 + ox, cy0 + oy, int(area[k]), "near_sun"))
                continue
        # Window with room for the background ring around the dilated component.
        ring_out = pad + 3
        wx0, wy0 = max(left[k] - ring_out, 0), max(top[k] - ring_out, 0)
        wx1, wy1 = min(left[k] + bw[k] + ring_out, W), min(top[k] + bh[k] + ring_out, H)
        x0, y0, x1, y1 = wx0, wy0, wx1, wy1
        win = img[y0:y1, x0:x1].astype(np.float32)
        lw = labels[y0:y1, x0:x1]
        comp = (lw == lab).astype(np.uint8)
        other = (lw != lab) & (lw != 0)
        m = cv2.dilate(comp, kernel).astype(bool) & ~other
        ring_all = cv2.dilate(comp, ring_kernel).astype(bool) & ~m
        ring = ring_all & ~other
        # Structure test: other compact candidates (a neighbouring LED) are not structure.
        ring_struct = ring_all & ~compact_label[lw]
        s_b = noise_of(cx0, cy0)
        b = float(np.median(win[ring])) if ring.sum() >= 8 else bg_of(cx0, cy0)
        if ring.sum() >= 24:
            # The ring's own noise: a block's statistics include any structure in the block (the
            # receiver's edge), which would inflate the reported sigma of a blob on a clean patch.
            s_b = max(float(np.mean(np.abs(win[ring] - b))) / np.sqrt(2 / np.pi), _QUANT_SIGMA)
        excess = win - b
        pk0 = float(np.max(np.where(comp.astype(bool), excess, -np.inf)))
        floor = cfg.peak_fraction * pk0
        wts = (np.clip(excess - floor, 0, None) if floor > 0 else excess) * m
        F = float(wts.sum())
        if F <= 0:
            rejected.append((cx0 + ox, cy0 + oy, int(area[k]), "too_small"))
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1]
        xc = float((wts * xx).sum() / F)
        yc = float((wts * yy).sum() / F)
        dx, dy = xx - xc, yy - yc
        # Second moments from the positive part only (noise in the padded ring would dominate them).
        wp = np.clip(wts, 0, None)
        Fp = float(wp.sum())
        sxx = float((wp * dx * dx).sum() / Fp)
        syy = float((wp * dy * dy).sum() / Fp)
        sxy = float((wp * dx * dy).sum() / Fp)
        tr, det = sxx + syy, sxx * syy - sxy * sxy
        disc = np.sqrt(max(tr * tr / 4 - det, 0.0))
        l1, l2 = tr / 2 + disc, max(tr / 2 - disc, 1e-9)
        elong = float(np.sqrt(l1 / l2))
        width = float(np.sqrt(tr / 2))
        pk_idx = np.unravel_index(np.argmax(np.where(comp.astype(bool), win, -np.inf)), win.shape)
        peak = float(win[pk_idx]) - b
        # Hot pixel: the brightest 8-neighbour (above background) against the peak.
        py, px = pk_idx
        nb = win[max(py - 1, 0):py + 2, max(px - 1, 0):px + 2].copy()
        nb[py - max(py - 1, 0), px - max(px - 1, 0)] = -np.inf
        neigh = float(nb.max()) - b
        saturated = bool(sat_counts[k] > 0)
        used = m & (wts > 0) if floor > 0 else m
        var_i = s_b * s_b + np.clip(excess, 0, None) / g_dn
        var_x = float((used * dx * dx * var_i).sum()) / F ** 2
        var_y = float((used * dy * dy * var_i).sum()) / F ** 2
        sigma = float(np.sqrt(0.5 * (var_x + var_y) + cfg.centroid_floor_px ** 2))
        snr = float(excess[m].sum()) / float(np.sqrt((m * var_i).sum()))
        row = (xc + ox, yc + oy, sigma, peak, F, int(area[k]), saturated, snr, width, elong)
        ring_max = float(win[ring_struct].max()) - b if ring_struct.any() else 0.0
        if peak < max(cfg.min_peak_sigma * s_b, 2 * min_contrast):
            rejected.append((xc + ox, yc + oy, int(area[k]), "low_contrast"))
        elif ring_max > max(cfg.adjacent_fraction * peak, cfg.threshold_sigma * s_b, min_contrast):
            rejected.append((xc + ox, yc + oy, int(area[k]), "touches_structure"))
        elif not saturated and neigh < cfg.hot_pixel_ratio * peak:
            rejected.append((xc + ox, yc + oy, int(area[k]), "hot_pixel"))
        elif elong > cfg.max_elongation:
            rejected.append((xc + ox, yc + oy, int(area[k]), "elongated"))
        elif width > cfg.max_width_px:
            rejected.append((xc + ox, yc + oy, int(area[k]), "too_wide"))
        else:
            blobs.append(row)
    return blobs, rejected


def _pack(blobs, rejected, info_kw) -> Detections:
    reasons = [r[3] for r in rejected]
    counts = {r: reasons.count(r) for r in REASONS if r in reasons}
    info = DetectionInfo(rejected_counts=counts, **info_kw)
    if not blobs:
        return _empty(info, list(zip(*rejected)) if rejected else None)
    cols = list(zip(*blobs))
    arrays = {k: np.asarray(c, dtype=bool if k == "saturated" else int if k == "area" else float)
              for k, c in zip(_BLOB_KEYS, cols)}
    order = np.lexsort((arrays["x"], arrays["y"]))
    arrays = {k: v[order] for k, v in arrays.items()}
    rej = list(zip(*rejected)) if rejected else ([], [], [], [])
    return Detections(**arrays, rejected_x=np.asarray(rej[0], float), rejected_y=np.asarray(rej[1], float),
                      rejected_area=np.asarray(rej[2], int), rejected_reason=np.asarray(rej[3], dtype=str), info=info)


def detect_leds(image, *, config: DetectorConfig | None = None, rois=None, roi_radius_px: float = 24.0,
                expected_shape=None, bit_depth: int | None = None) -> Detections:
    """Detect NIR LED spots in a frame.

    Parameters
    ----------
    image : (H, W) uint8 or uint16 array
        Raw frame [DN]. See :func:`check_frame` for what is accepted.
    config : DetectorConfig, optional
        Thresholds and filters (defaults suit the cabletrack sensors: 5 sigma, blocks of 32 px).
    rois : (m, 2) array, optional
        Predicted LED positions [px]; when given, only square windows of half side
        ``roi_radius_px`` around them are processed (tracking mode). Duplicates from overlapping
        windows are merged. Predictions outside the frame are ignored.
    roi_radius_px : float
        Half side of the region-of-interest windows [px]; must exceed a spot's radius by a margin.
    expected_shape : (H, W), optional
        The camera's image size; a frame of another size raises ValueError.
    bit_depth : int, optional
        Bits per pixel (8 for uint8; 10, 12, 14 or 16 for uint16; default inferred).

    Returns
    -------
    Detections
        The blobs (sorted by y then x), the rejected components with their reasons, and an info
        record. A frame without LEDs gives an empty result.
    """
    cfg = (config or DetectorConfig()).validated()
    img, bits = check_frame(image, expected_shape=expected_shape, bit_depth=bit_depth)
    raw = image[..., 0] if image.ndim == 3 else image
    note = _with_bit_depth(raw, bit_depth)[2] if raw.dtype != np.uint8 else None
    sat = 2 ** bits - 1
    g_dn = cfg.electrons_per_dn or cfg.full_well_e / sat
    min_contrast = cfg.min_contrast_dn * sat / 255.0
    if rois is None:
        step = cfg.sample_step_px if img.size < 2e6 else max(cfg.sample_step_px, min(4, cfg.block_px // 8))
        bg, noise = background_map(img, cfg.block_px, step)
        noise = np.maximum(noise, _QUANT_SIGMA)
        thr_small = bg + np.maximum(cfg.threshold_sigma * noise, min_contrast)
        thr_small = np.minimum(np.ceil(thr_small), sat).astype(img.dtype)
        thr_full = _upsample(thr_small, cfg.block_px, img.shape)
        mask = cv2.compare(img, thr_full, cv2.CMP_GT)
        blobs, rejected, ncomp = [], [], 0
        for (x0, y0, x1, y1), sub_mask in _clusters(mask, cfg.block_px, cfg.pad_px + 4):
            n, labels, stats, cents = cv2.connectedComponentsWithStats(sub_mask, connectivity=8, ltype=cv2.CV_32S)
            ncomp += n - 1
            bl, rj = _measure(img[y0:y1, x0:x1], labels, stats, cents,
                              lambda x, y, ox=x0, oy=y0: _sample_bilinear(bg, cfg.block_px, x + ox, y + oy),
                              lambda x, y, ox=x0, oy=y0: _sample_bilinear(noise, cfg.block_px, x + ox, y + oy),
                              sat, cfg, g_dn, min_contrast, offset=(x0, y0))
            blobs += bl
            rejected += rj
        info_kw = dict(mode="full", bit_depth=bits, saturation_dn=sat, background_dn=float(np.median(bg)),
                       noise_dn=float(np.median(noise)), n_components=int(ncomp), warnings=(note,) if note else ())
        return _pack(blobs, rejected, info_kw)

    pts = np.asarray(rois, dtype=float).reshape(-1, 2) if np.size(rois) else np.zeros((0, 2))
    if not np.isfinite(roi_radius_px) or roi_radius_px < 4:
        raise ValueError(f"roi_radius_px must be at least 4 px, got {roi_radius_px}")
    r = int(np.ceil(roi_radius_px))
    H, W = img.shape
    blobs, rejected, bgs, noises, ncomp = [], [], [], [], 0
    for u, v in pts:
        if not (np.isfinite(u) and np.isfinite(v)) or u < -r or v < -r or u > W - 1 + r or v > H - 1 + r:
            continue
        x0, y0 = max(int(round(u)) - r, 0), max(int(round(v)) - r, 0)
        x1, y1 = min(int(round(u)) + r + 1, W), min(int(round(v)) + r + 1, H)
        if x1 - x0 < 4 or y1 - y0 < 4:
            continue
        win = img[y0:y1, x0:x1]
        wb, wn = background_map(win, max(win.shape), 1)
        b, s = float(wb[0, 0]), max(float(wn[0, 0]), _QUANT_SIGMA)
        thr = min(np.ceil(b + max(cfg.threshold_sigma * s, min_contrast)), sat)
        n, labels, stats, cents = _components(win, np.full_like(win, int(thr)))
        ncomp += n - 1
        bl, rj = _measure(win, labels, stats, cents, lambda x, y: b, lambda x, y: s, sat, cfg, g_dn, min_contrast,
                          offset=(x0, y0), roi_shape=(W, H))
        blobs += bl
        rejected += rj
        bgs.append(b)
        noises.append(s)
    # Merge duplicates from overlapping windows.
    kept = []
    for row in blobs:
        if all(np.hypot(row[0] - k[0], row[1] - k[1]) > 0.5 for k in kept):
            kept.append(row)
    info_kw = dict(mode="roi", bit_depth=bits, saturation_dn=sat,
                   background_dn=float(np.median(bgs)) if bgs else float("nan"),
                   noise_dn=float(np.median(noises)) if noises else float("nan"), n_components=int(ncomp),
                   warnings=(note,) if note else ())
    return _pack(kept, rejected, info_kw)


def load_frame(path) -> np.ndarray:
    """Read an image file as a raw grey frame (uint8 or uint16, unchanged depth).

    Colour images are converted to grey. Raises ValueError when the file is missing or cannot be
    decoded (corrupt or not an image).
    """
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"no image file {str(path)!r}")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"cannot decode {str(path)!r} as an image (corrupt, empty or unsupported format)")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    return img

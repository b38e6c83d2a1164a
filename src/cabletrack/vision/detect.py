"""NIR LED detection: frame -> blobs (sub-pixel centroid, uncertainty, peak, area, saturation).

Pipeline (one frame, 8, 12 or 16 bit):

1. Background and noise: medians and clipped mean absolute deviations of blocks of
   ``block_px`` x ``block_px`` pixels (sampled on a sparse grid for speed), interpolated bilinearly
   over the frame. Robust to the spots themselves (they cover a tiny fraction of a block) and it
   follows the slow gradients of sky, mirror field and bloom.
2. Threshold: ``background + max(threshold_sigma * noise, min_contrast_dn)``; 8-connected
   components of the pixels above it (OpenCV ``connectedComponentsWithStats``). The frame is read
   once (each block's maximum); only blocks whose maximum exceeds their neighbourhood's lowest
   threshold are compared pixel by pixel and labelled, in crops around clusters of lit blocks.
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

Steps 1 and 4 and the ROI mode run as compiled kernels (``_kernels``, numba) with the arithmetic of
the numpy formulation above (float32 pixels and weights). Memory per frame: no full-frame copy of
any type (an 8-bit frame is not even scanned for its maximum); the block maps, a crop of mask and
labels per cluster of lit blocks, and a few windows per candidate.

Frames are arrays; pixel coordinates follow docs/conventions.md (origin at the centre of the
top-left pixel, x right, y down). Library code: no printing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields
from functools import lru_cache

import cv2
import numpy as np

from . import _kernels as _k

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
    if bit_depth not in (8, 10, 12, 14, 16) or (img.dtype == np.uint8 and bit_depth != 8):
        raise ValueError(f"bit_depth must be 8 for uint8 frames or 10, 12, 14, 16 for uint16, got {bit_depth}")
    vmax = 255 if img.dtype == np.uint8 else int(img.max())  # an 8-bit frame needs no pass over it
    if vmax > 2 ** bit_depth - 1:
        raise ValueError(f"frame has values up to {vmax}, above the {bit_depth}-bit range (corrupt frame or "
                         f"wrong bit_depth)")
    return np.ascontiguousarray(img), bit_depth


def background_map(img: np.ndarray, block_px: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Block medians and MAD-based noise of a frame.

    img: (H, W) frame. Returns (bg, noise), each (ceil(H/block), ceil(W/block)) float32 [DN]; block
    (i, j) covers rows i*block .. (i+1)*block-1, sampled at every ``step``-th pixel in each
    direction (edge-padded to whole blocks). noise: Gaussian-equivalent sigma from the mean absolute
    deviation of the pixels within 4 MAD-sigmas of the median (unlike the MAD it is not stuck on
    integers for quantised low-noise frames). Compiled: a histogram per block (exact medians) for
    frames of 12 bits or less; no copy of the frame.
    """
    img = np.ascontiguousarray(img)
    bits = 8 if img.dtype == np.uint8 else max(int(img.max()).bit_length(), 1)
    return _k.block_stats(img, int(block_px), int(step), bits)


def _upsample(small: np.ndarray, block_px: int, shape) -> np.ndarray:
    """Bilinear interpolation of a block map (values at block centres) to the full frame."""
    nby, nbx = small.shape
    full = cv2.resize(small, (nbx * block_px, nby * block_px), interpolation=cv2.INTER_LINEAR)
    return full[:shape[0], :shape[1]]


def _upsample_blocks(small: np.ndarray, block_px: int, by0: int, by1: int, bx0: int, bx1: int, shape) -> np.ndarray:
    """The part of ``_upsample(small, ...)`` over blocks [by0, by1) x [bx0, bx1), clipped to the frame:
    the same values (a bilinear tile needs only its neighbouring block centres, so one block of margin
    suffices), at a cost proportional to its area."""
    nby, nbx = small.shape
    my0, mx0 = max(by0 - 1, 0), max(bx0 - 1, 0)
    my1, mx1 = min(by1 + 1, nby), min(bx1 + 1, nbx)
    sub = np.ascontiguousarray(small[my0:my1, mx0:mx1])
    # cv2 clamps at the sub-map's border: exact only where the sub-map's border is the frame's or
    # lies a block beyond the part kept.
    full = cv2.resize(sub, ((mx1 - mx0) * block_px, (my1 - my0) * block_px), interpolation=cv2.INTER_LINEAR)
    oy, ox = (by0 - my0) * block_px, (bx0 - mx0) * block_px
    h = min(by1 * block_px, shape[0]) - by0 * block_px
    w = min(bx1 * block_px, shape[1]) - bx0 * block_px
    return full[oy:oy + h, ox:ox + w]


def _lit_crops(img: np.ndarray, thr_small: np.ndarray, block: int, margin: int):
    """The threshold pass: ((x0, y0, x1, y1), crop_mask) for each cluster of lit blocks, or None when
    the frame is densely lit (more than 5 % of its pixels above threshold).

    One read of the frame (each block's maximum); a block whose maximum is not above the smallest
    threshold of its 3 x 3 neighbourhood holds no pixel above the (bilinear) threshold, so only the
    other blocks are compared pixel by pixel. The blocks holding mask pixels are grouped into
    8-connected clusters; a connected component of the mask never spans two clusters, so labelling
    each cluster's crop (padded by ``margin`` px of image for the background rings, other clusters
    masked out) gives the same components as labelling the whole frame, at a cost proportional to
    the lit area.
    """
    H, W = img.shape
    bmax = _k.block_max(img, block)
    lo = cv2.erode(thr_small, np.ones((3, 3), np.uint8))
    maybe = (bmax > lo).astype(np.uint8)
    if not maybe.any():
        return []
    n, glab, gstats, _ = cv2.connectedComponentsWithStats(maybe, connectivity=8, ltype=cv2.CV_32S)
    nby, nbx = maybe.shape
    lit = np.zeros((nby, nbx), np.uint8)
    parts = []  # (bx, by, bw, bh, mask of the candidate cluster's blocks)
    total = 0
    for k in range(1, n):
        bx, by, bw, bh = (int(v) for v in gstats[k, :4])
        thr = _upsample_blocks(thr_small, block, by, by + bh, bx, bx + bw, img.shape)
        y0, x0 = by * block, bx * block
        m = cv2.compare(img[y0:y0 + thr.shape[0], x0:x0 + thr.shape[1]], thr, cv2.CMP_GT)
        own = glab[by:by + bh, bx:bx + bw] == k
        if not own.all():
            m &= np.repeat(np.repeat(own, block, 0), block, 1)[:m.shape[0], :m.shape[1]].astype(np.uint8) * 255
        cnt = cv2.countNonZero(m)
        if cnt == 0:
            continue
        total += cnt
        # which of these blocks hold mask pixels
        ph, pw = bh * block - m.shape[0], bw * block - m.shape[1]
        mp = np.pad(m, ((0, ph), (0, pw))) if ph or pw else m
        lit[by:by + bh, bx:bx + bw] |= mp.reshape(bh, block, bw, block).max(axis=(1, 3)) > 0
        parts.append((bx, by, bw, bh, m))
    if total > 0.05 * H * W:
        return None
    if not parts:
        return []
    owner = np.zeros((nby, nbx), np.int32)  # which candidate cluster holds a block
    for i, (bx, by, bw, bh, _) in enumerate(parts):
        owner[by:by + bh, bx:bx + bw][lit[by:by + bh, bx:bx + bw] > 0] = i
    n2, glab2, gstats2, _ = cv2.connectedComponentsWithStats(lit, connectivity=8, ltype=cv2.CV_32S)
    crops = []
    for k in range(1, n2):
        bx, by, bw, bh = (int(v) for v in gstats2[k, :4])
        gl = glab2[by:by + bh, bx:bx + bw] == k
        iy, ix = np.argwhere(gl)[0]
        cbx, cby, _, _, cm = parts[owner[by + iy, bx + ix]]
        x0, y0 = max(bx * block - margin, 0), max(by * block - margin, 0)
        x1, y1 = min((bx + bw) * block + margin, W), min((by + bh) * block + margin, H)
        sub = np.zeros((y1 - y0, x1 - x0), np.uint8)
        # the cluster's own blocks, from its candidate cluster's mask
        px0, py0 = bx * block, by * block
        px1, py1 = min((bx + bw) * block, W), min((by + bh) * block, H)
        own = np.repeat(np.repeat(gl, block, 0), block, 1)[:py1 - py0, :px1 - px0]
        src = cm[py0 - cby * block:py1 - cby * block, px0 - cbx * block:px1 - cbx * block]
        sub[py0 - y0:py1 - y0, px0 - x0:px1 - x0] = np.where(own, src, 0)
        crops.append(((x0, y0, x1, y1), sub))
    return crops


@lru_cache(maxsize=64)
def _kernel_params(cfg: "DetectorConfig", g_dn: float, min_contrast: float) -> np.ndarray:
    return np.array([cfg.threshold_sigma, cfg.max_area_px, cfg.max_saturated_px, cfg.min_area_px, cfg.max_elongation,
                     cfg.max_width_px, cfg.hot_pixel_ratio, cfg.sun_margin, cfg.pad_px, cfg.adjacent_fraction,
                     cfg.peak_fraction, g_dn, cfg.centroid_floor_px, cfg.max_candidates, cfg.min_peak_sigma,
                     min_contrast], float)


@lru_cache(maxsize=64)
def _validated(cfg: "DetectorConfig") -> "DetectorConfig":
    return cfg.validated()


_REASON_ARRAY = np.array(REASONS)


def _pack(rows: np.ndarray, info_kw) -> Detections:
    """Detections from the kernels' rows (x, y, sigma, peak, flux, area, saturated, snr, width,
    elongation, code): blobs (code -1) sorted by y then x, the rest as rejected with their reasons."""
    code = rows[:, 10].astype(int)
    is_rej = code >= 0
    rej = rows[is_rej]
    reasons = _REASON_ARRAY[code[is_rej]]
    counts = np.bincount(code[is_rej], minlength=len(REASONS))
    info = DetectionInfo(rejected_counts={r: int(c) for r, c in zip(REASONS, counts) if c}, **info_kw)
    b = rows[~is_rej]
    order = np.lexsort((b[:, 0], b[:, 1]))
    b = b[order]
    arrays = {k: b[:, i].astype(bool if k == "saturated" else int if k == "area" else float)
              for i, k in enumerate(_BLOB_KEYS)}
    return Detections(**arrays, rejected_x=rej[:, 0].copy(), rejected_y=rej[:, 1].copy(),
                      rejected_area=rej[:, 5].astype(int), rejected_reason=reasons.astype(str), info=info)


def _measure_crop(img, mask, bg, noise, block, offset, sat, params):
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
    x0, y0 = offset
    rows = _k.measure(img, labels, n, stats.astype(np.int64), cents, bg, noise, block, float(x0), float(y0),
                      float(x0), float(y0), 0, 0, sat, params)
    return rows, n - 1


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
    cfg = _validated(config or DetectorConfig())
    img, bits = check_frame(image, expected_shape=expected_shape, bit_depth=bit_depth)
    raw = image[..., 0] if image.ndim == 3 else image
    note = _with_bit_depth(raw, bit_depth)[2] if raw.dtype != np.uint8 else None
    sat = 2 ** bits - 1
    g_dn = cfg.electrons_per_dn or cfg.full_well_e / sat
    min_contrast = cfg.min_contrast_dn * sat / 255.0
    params = _kernel_params(cfg, float(g_dn), float(min_contrast))
    if rois is None:
        step = cfg.sample_step_px if img.size < 2e6 else max(cfg.sample_step_px, min(4, cfg.block_px // 8))
        bg, noise = _k.block_stats(img, cfg.block_px, step, bits)
        noise = np.maximum(noise, _QUANT_SIGMA)
        thr_small = bg + np.maximum(cfg.threshold_sigma * noise, min_contrast)
        thr_small = np.minimum(np.ceil(thr_small), sat).astype(img.dtype)
        bg64, noise64 = bg.astype(float), noise.astype(float)
        crops = _lit_crops(img, thr_small, cfg.block_px, cfg.pad_px + 4)
        if crops is None:  # densely lit (not an NIR LED scene): the whole frame as one crop
            mask = cv2.compare(img, _upsample(thr_small, cfg.block_px, img.shape), cv2.CMP_GT)
            crops = [((0, 0, img.shape[1], img.shape[0]), mask)]
        chunks, ncomp = [np.zeros((0, _k.NCOL))], 0
        for (x0, y0, x1, y1), sub_mask in crops:
            rows, nc = _measure_crop(img[y0:y1, x0:x1], sub_mask, bg64, noise64, cfg.block_px, (x0, y0), sat, params)
            chunks.append(rows)
            ncomp += nc
        info_kw = dict(mode="full", bit_depth=bits, saturation_dn=sat, background_dn=float(np.median(bg)),
                       noise_dn=float(np.median(noise)), n_components=int(ncomp), warnings=(note,) if note else ())
        return _pack(np.concatenate(chunks), info_kw)

    pts = np.asarray(rois, dtype=float).reshape(-1, 2) if np.size(rois) else np.zeros((0, 2))
    if not np.isfinite(roi_radius_px) or roi_radius_px < 4:
        raise ValueError(f"roi_radius_px must be at least 4 px, got {roi_radius_px}")
    r = int(np.ceil(roi_radius_px))
    rows, summary = _k.roi_detect(img, np.ascontiguousarray(pts), r, sat, bits, params)
    info_kw = dict(mode="roi", bit_depth=bits, saturation_dn=sat, background_dn=float(summary[0]),
                   noise_dn=float(summary[1]), n_components=int(summary[2]), warnings=(note,) if note else ())
    return _pack(rows, info_kw)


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

"""The calibration board and its detection in images: chessboard corners and dot-grid centres.

``Board`` describes a planar target in OpenCV's pattern-size convention; ``detect_pattern`` finds
its feature points in one image (``detect_pattern_info`` also says which detector setting found
them) and ``detect_views`` in a set of images, with the reason for each image where the board was
not found. OpenCV's default detectors are tried first, then fallbacks that make no assumption on
the image's look (local range, CLAHE [2], half scale, both polarities) with blob sizes that follow
from the grid and the image; every grid found must pass ``grid_consistency``.

References
----------
[1] A. Duda and U. Frese, "Accurate Detection and Localization of Checkerboard Corners for
    Calibration", BMVC 2018 (OpenCV's ``findChessboardCornersSB``).
[2] K. Zuiderveld, "Contrast Limited Adaptive Histogram Equalization", Graphics Gems IV,
    pp. 474-485, Academic Press, 1994.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

log = logging.getLogger(__name__)

PATTERNS = ("chessboard", "circles", "acircles")

# ---------------------------------------------------------------------------- board
@dataclass(frozen=True)
class Board:
    """A planar calibration target, in OpenCV's pattern-size convention.

    pattern : 'chessboard' | 'circles' | 'acircles'
    cols, rows : inner corners (chessboard) or dots per row / number of rows (OpenCV's patternSize)
    spacing_m : square size, or dot pitch [m]; for 'acircles' the object points are OpenCV's
        ``((2 j + i % 2) s, i s, 0)``: dots in a row are 2 s apart, rows s apart
    dot_radius_m : dot radius [m] (default 0.25 s for 'circles', 0.3 s for 'acircles')
    margin_m : white border around the pattern [m] (default one spacing)
    """

    pattern: str
    cols: int
    rows: int
    spacing_m: float
    dot_radius_m: float | None = None
    margin_m: float | None = None

    def __post_init__(self):
        if self.pattern not in PATTERNS:
            raise ValueError(f"unknown pattern {self.pattern!r}; expected one of {PATTERNS}")
        if int(self.cols) < 2 or int(self.rows) < 2:
            raise ValueError(f"pattern size must be at least 2 x 2, got cols={self.cols}, rows={self.rows}")
        if self.pattern == "chessboard" and int(self.cols) < 3 and int(self.rows) < 3:
            raise ValueError("a chessboard needs at least 3 inner corners along one side")
        if not (self.spacing_m > 0 and math.isfinite(self.spacing_m)):
            raise ValueError(f"spacing_m must be a positive length in metres, got {self.spacing_m}")
        if self.dot_radius_m is not None and not 0 < self.dot_radius_m < 0.5 * self.spacing_m * (
                1.4 if self.pattern == "acircles" else 1.0):
            raise ValueError(f"dot_radius_m must be positive and leave the dots apart, got {self.dot_radius_m}")

    @property
    def n_points(self) -> int:
        return int(self.cols) * int(self.rows)

    @property
    def radius_m(self) -> float:
        if self.dot_radius_m is not None:
            return self.dot_radius_m
        return self.spacing_m * (0.25 if self.pattern == "circles" else 0.3)

    def object_points(self) -> np.ndarray:
        """(cols*rows, 3) feature points in the board frame, OpenCV's order (row by row). [m]"""
        i, j = np.divmod(np.arange(self.n_points), int(self.cols))
        s = self.spacing_m
        x = (2 * j + i % 2) * s if self.pattern == "acircles" else j * s
        return np.column_stack([x, i * s, np.zeros(self.n_points)]).astype(float)

    def extent_m(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the printed board, border included, in the board frame. [m]"""
        s = self.spacing_m
        m = s if self.margin_m is None else self.margin_m
        p = self.object_points()
        if self.pattern == "chessboard":
            return (-s - m, -s - m, p[:, 0].max() + s + m, p[:, 1].max() + s + m)
        r = self.radius_m
        return (-r - m, -r - m, p[:, 0].max() + r + m, p[:, 1].max() + r + m)


# ---------------------------------------------------------------------------- detection
@dataclass
class View:
    """Detected feature points of one image: name, (n, 2) pixels in the board's order, and the
    detector setting that found them (``detect_pattern_info``; "" when not detected here)."""

    name: str
    points_px: np.ndarray
    detector: str = ""


def _as_grey(image) -> tuple[np.ndarray | None, str]:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.size == 0:
        return None, f"not a grey or colour image (shape {img.shape})"
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img, ""


def detect_pattern(image: np.ndarray, board: Board, *, subpix: bool = True) -> tuple[np.ndarray | None, str]:
    """Find the board's feature points in one image.

    image : (h, w) or (h, w, 3) uint8
    Returns ((n, 2) pixels [px] in the board's order, "") or (None, reason).
    ``detect_pattern_info`` gives the detector setting that found the board too.
    """
    pts, why, _ = detect_pattern_info(image, board, subpix=subpix)
    return pts, why


def detect_pattern_info(image: np.ndarray, board: Board, *, subpix: bool = True
                        ) -> tuple[np.ndarray | None, str, str]:
    """``detect_pattern`` and the name of the detector setting that found the board ("" if none).

    Settings are tried in order, OpenCV's defaults first, until one gives a grid that passes
    ``grid_consistency`` (each point within ``CONSISTENCY_TOL`` spacings of where the quadratic map
    of its neighbours puts it), so that no threshold depends on the images' look:

    - chessboard: ``findChessboardCornersSB`` (normalised, accuracy mode) on the image, on its
      CLAHE-equalised copy, on the local-contrast image (``local_contrast``), then the exhaustive
      search, then the classic quad detector (adaptive threshold). Corners are refined with
      ``cornerSubPix`` (window a third of the smallest corner spacing, at most 5 px) when ``subpix``.
    - dots: ``findCirclesGrid`` (symmetric or asymmetric, then its clustering variant) with OpenCV's
      default blob detector on the image; then with a blob detector whose area range follows the
      grid and the image size (``dot_area_limits_px``) on the image, on the local-contrast images
      (dark dots on a bright card whatever the light), on the CLAHE image, at half scale (blur),
      and all of it for light dots on a dark card. Centres are the blob detector's: the mean of
      the dot's contour centres over its thresholds (50 to 220 in steps of 10), which for a
      symmetric dot does not move with lighting or blur; ``subpix`` is for chessboard corners.
    """
    img, why = _as_grey(image)
    if img is None:
        return None, why, ""
    if board.pattern == "chessboard":
        return _detect_chessboard(img, board, subpix)
    return _detect_dot_grid(img, board)


# consistency bound of a found grid: the largest distance of a point from the quadratic map of
# its neighbours [spacings]; 4 x the largest on clean real photos and rendered fisheye views, and
# a third of a dot radius: a stray blob, a wrong dot or a dot half washed out by glare is further
CONSISTENCY_TOL = 0.1


def grid_consistency(pts: np.ndarray, board: Board) -> tuple[np.ndarray, np.ndarray]:
    """How far each found point is from where its neighbours put it.

    For every point, a quadratic map from the board plane to the image (u and v each a
    second-degree polynomial of the board coordinates) is fitted by least squares to its 12 nearest
    neighbours on the board (the point itself left out) and the point is predicted from it. Over a
    few spacings a quadratic follows perspective and smooth lens distortion closely (0.014
    spacings at most on real 640 x 512 photos, 0.03 on rendered fisheye chessboards); a dot taken
    from a stray blob, a missed dot or a mislabelled row does not fit it.

    pts : (n, 2) found points [px] in the board's order
    Returns (n,) distances in units of the local spacing (the image length of one spacing at that
    point, from the fitted map's derivatives) [1], and the (n, 2) predicted points [px].
    """
    obj = board.object_points()[:, :2] / board.spacing_m
    pts = np.asarray(pts, float)
    n = len(pts)
    d = np.linalg.norm(obj[:, None] - obj[None], axis=-1)
    nb = np.argsort(d, axis=1, kind="stable")[:, 1:13]  # (n, 12) neighbours, self (distance 0) left out
    rel = obj[nb] - obj[:, None]  # (n, 12, 2) board offsets from the point [spacings]
    x, y = rel[..., 0], rel[..., 1]
    A = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=-1)  # (n, 12, 6)
    coef = np.array([np.linalg.lstsq(A[k], pts[nb[k]], rcond=None)[0] for k in range(n)])  # (n, 6, 2)
    pred = coef[:, 0]  # the map at the point itself (offset 0)
    step = 0.5 * (np.linalg.norm(coef[:, 1], axis=-1) + np.linalg.norm(coef[:, 2], axis=-1))
    return np.linalg.norm(pts - pred, axis=1) / np.maximum(step, 1e-9), pred


def _inconsistency(pts: np.ndarray, board: Board) -> str:
    """"" if the grid passes ``grid_consistency``, otherwise the reason."""
    dev, _ = grid_consistency(pts, board)
    bad = ~(dev < CONSISTENCY_TOL)
    if not bad.any():
        return ""
    k = int(np.nanargmax(np.where(np.isnan(dev), np.inf, dev)))
    r, c = divmod(k, int(board.cols))
    return (f"point {k} (row {r}, column {c}) lies {dev[k]:.3f} spacings from where its neighbours put it "
            f"(bound {CONSISTENCY_TOL}); {int(bad.sum())} such point(s)")


def noise_sigma(img: np.ndarray) -> float:
    """A robust estimate of the image noise's standard deviation [grey levels]: the MAD of the
    difference from the 3 x 3 median, scaled to a Gaussian sigma (1.4826 x MAD / 0.86, the
    difference having about 0.86 of the noise's own sigma), at least 0.5."""
    diff = img.astype(np.float64) - cv2.medianBlur(img, 3)
    return max(0.5, 1.4826 * float(np.median(np.abs(diff))) / 0.86)


def local_contrast(img: np.ndarray, kernel_px: int, *, noise: float | None = None) -> np.ndarray:
    """The image stretched to its local range: dark features narrower than ``kernel_px`` [px]
    become black on white, whatever the lighting (glare, a dim card, a dark room around it).

    The local bright level is the morphological closing with a ``kernel_px`` square (it fills
    dark features smaller than the kernel), the local dark level the erosion (the darkest pixel
    within the kernel), both box-blurred over the kernel so that their steps do not cut dots at
    their edges. Pure noise of sigma s reaches a range of about 2 s sqrt(2 ln k^2) over k^2
    pixels (the expected extremes of as many Gaussian samples); where the local range is below
    1.5 times that (s from ``noise_sigma``) the image holds nothing but noise there and turns white.
    Returns uint8, 255 (I - dark) / (bright - dark).
    """
    k = int(max(3, kernel_px)) | 1
    se = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    f = img.astype(np.float32)
    hi = cv2.blur(cv2.morphologyEx(f, cv2.MORPH_CLOSE, se), (k, k))
    lo = cv2.blur(cv2.erode(f, se), (k, k))
    sigma = noise_sigma(img) if noise is None else noise
    rng = hi - lo
    out = np.clip(255.0 * (f - lo) / np.maximum(rng, 1e-6), 0, 255)
    out[rng < 3.0 * sigma * math.sqrt(2.0 * math.log(k * k))] = 255
    return out.astype(np.uint8)


def _clahe(img: np.ndarray) -> np.ndarray:
    return cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8)).apply(img)


def dot_area_limits_px(image_shape, board: Board) -> tuple[float, float, float]:
    """Blob-size limits that follow from the grid and the image, not from any image's look.

    The whole grid is in the image, so one spacing is at most the image diagonal over the grid's
    longest side in spacings, and a dot is narrower than the distance to its nearest neighbour
    (1 spacing for the symmetric grid, sqrt(2) for the asymmetric one). A dot narrower than 3 px
    has no centre to speak of.

    Returns (min_area, max_area, max_diameter) [px^2, px^2, px].
    """
    h, w = image_shape[:2]
    c, r = int(board.cols), int(board.rows)
    span = max(2 * c - 1, r - 1) if board.pattern == "acircles" else max(c - 1, r - 1)
    nn = math.sqrt(2.0) if board.pattern == "acircles" else 1.0
    d_max = nn * math.hypot(w, h) / max(span, 1)
    return math.pi * 1.5 ** 2, math.pi / 4 * d_max ** 2, d_max


def _blob_params(min_area: float, max_area: float) -> cv2.SimpleBlobDetector_Params:
    """OpenCV's default blob detector (thresholds 50..220 in steps of 10, dark blobs), with this
    area range [px^2] and shape limits loose enough for tilted, blurred dots."""
    p = cv2.SimpleBlobDetector_Params()
    p.filterByArea = True
    p.minArea = float(min_area)
    p.maxArea = float(max_area)
    p.filterByCircularity = False
    p.filterByConvexity = True
    p.minConvexity = 0.8
    p.filterByInertia = True
    p.minInertiaRatio = 0.05  # a dot seen at 87 degrees from its normal
    p.minDistBetweenBlobs = 2
    return p


def sized_blob_detector(src: np.ndarray, board: Board) -> cv2.SimpleBlobDetector:
    """A blob detector for this image whose area range follows the grid: between the limits of
    ``dot_area_limits_px``, and no smaller than a quarter of the area of the ``n_points``-th
    largest blob found within them (the dots are the board's ``n_points`` largest dark blobs or
    among them; a quarter leaves room for the perspective's shrinking of the far dots). Speckles
    of noise and print, far smaller than the dots, are left out."""
    a0, a1, _ = dot_area_limits_px(src.shape, board)
    sizes = sorted((k.size for k in cv2.SimpleBlobDetector_create(_blob_params(a0, a1)).detect(src)), reverse=True)
    if len(sizes) > board.n_points:
        a0 = max(a0, math.pi / 4 * (0.5 * sizes[board.n_points - 1]) ** 2)  # KeyPoint.size: diameter [px]
    return cv2.SimpleBlobDetector_create(_blob_params(a0, a1))


def _dot_attempts(img: np.ndarray, board: Board):
    """(name, image for the blob detector, detector, scale of the image) in the order tried."""
    _, _, d_max = dot_area_limits_px(img.shape, board)
    noise = noise_sigma(img)
    for light in (False, True):
        src = 255 - img if light else img
        tag = " (light dots)" if light else ""
        yield "OpenCV default blobs" + tag, src, cv2.SimpleBlobDetector_create(), 1
        # kernels from small to the largest possible dot: the smallest that holds a dot is best
        # (a larger one reaches past the card's edge and skews the dots near it)
        ks = [int(1.2 * d_max / 2 ** m) for m in range(8) if 1.2 * d_max / 2 ** m >= 9][::-1]
        for k in ks:
            lc = local_contrast(src, k, noise=noise)
            yield f"local contrast {k | 1} px{tag}", lc, sized_blob_detector(lc, board), 1
        yield "sized blobs" + tag, src, sized_blob_detector(src, board), 1
        eq = _clahe(src)
        yield "CLAHE" + tag, eq, sized_blob_detector(eq, board), 1
        half = cv2.pyrDown(src)
        yield "half scale" + tag, half, sized_blob_detector(half, board), 2


def dot_centres_local(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Dark dots' centres re-measured in the image itself, each against its own surroundings.

    Around each point, in a window of half the distance to its nearest neighbour, the dot is cut
    at five levels between the window's 5th and 95th grey percentiles (30 to 70 % of the way) and
    the centroid of the dark region that holds the point (or, failing that, the one nearest to it)
    is taken at each level; the centre is their mean. Local levels follow glare, a dim card and
    low contrast, and a symmetric dot's centroid does not depend on the level. A dot whose region
    touches the window's edge (merged with something dark) keeps its former centre.

    img : (h, w) uint8, dark dots; pts : (n, 2) [px]. Returns (n, 2) [px].
    """
    h, w = img.shape
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    out = pts.copy()
    for k, (c, r) in enumerate(zip(pts, 0.5 * d.min(axis=1))):
        x0, x1 = int(max(0, np.floor(c[0] - r))), int(min(w, np.ceil(c[0] + r) + 1))
        y0, y1 = int(max(0, np.floor(c[1] - r))), int(min(h, np.ceil(c[1] + r) + 1))
        win = img[y0:y1, x0:x1]
        if win.shape[0] < 5 or win.shape[1] < 5:
            continue
        lo, hi = np.percentile(win, [5, 95])
        cx, cy = c[0] - x0, c[1] - y0
        cents = []
        for f in (0.3, 0.4, 0.5, 0.6, 0.7):
            mask = (win < lo + f * (hi - lo)).astype(np.uint8)
            n, lab, stats, cen = cv2.connectedComponentsWithStats(mask, connectivity=8)
            if n < 2:
                continue
            i = lab[min(int(round(cy)), win.shape[0] - 1), min(int(round(cx)), win.shape[1] - 1)]
            if i == 0:
                i = 1 + int(np.argmin(np.hypot(cen[1:, 0] - cx, cen[1:, 1] - cy)))
            sx, sy, sw, sh = stats[i, :4]
            if sx == 0 or sy == 0 or sx + sw == win.shape[1] or sy + sh == win.shape[0]:
                continue
            cents.append(cen[i])
        if len(cents) >= 3:
            out[k] = np.mean(cents, axis=0) + [x0, y0]
    return out


def _detect_dot_grid(img: np.ndarray, board: Board) -> tuple[np.ndarray | None, str, str]:
    size = (int(board.cols), int(board.rows))
    flag = cv2.CALIB_CB_SYMMETRIC_GRID if board.pattern == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    kind = "symmetric" if board.pattern == "circles" else "asymmetric"
    inconsistent, tried = "", 0
    for name, src, det, scale in _dot_attempts(img, board):
        tried += 1
        for extra in (0, cv2.CALIB_CB_CLUSTERING):
            try:
                ok, centers = cv2.findCirclesGrid(src, size, flags=flag | extra, blobDetector=det)
            except cv2.error:
                ok, centers = False, None
            if not ok or centers is None or len(centers) != board.n_points:
                continue
            pts = centers.reshape(-1, 2).astype(np.float64)
            if scale != 1:  # pixel centres of a pyrDown image: x_full = 2 x_half + 0.5
                pts = scale * pts + 0.5 * (scale - 1)
            pts = _right_handed(pts, board)
            if not name.startswith("OpenCV default"):  # centres from a transformed image: re-measure
                pts = dot_centres_local(255 - img if "light dots" in name else img, pts)
            why = _inconsistency(pts, board)
            if why:
                inconsistent = inconsistent or f"{name}: {why}"
                continue
            return pts, "", name + (" + clustering" if extra else "")
    if inconsistent:
        return None, (f"{kind} dot grid of {size[0]} x {size[1]} found but inconsistent (a dot mislocated or a "
                      f"stray blob taken for one): {inconsistent}"), ""
    n = len(cv2.SimpleBlobDetector_create().detect(img))
    return None, (f"{kind} dot grid of {size[0]} x {size[1]} not found by any of {tried} detector settings "
                  f"(OpenCV's default blob detector sees {n} blobs; {board.n_points} dots needed)"), ""


def _detect_chessboard(img: np.ndarray, board: Board, subpix: bool) -> tuple[np.ndarray | None, str, str]:
    size = (int(board.cols), int(board.rows))
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
    # the exhaustive searches are slower: only when the quick ones fail
    sq = int(round(min(img.shape) / (max(size) + 1)))
    attempts = [("sector-based", img, flags), ("sector-based on CLAHE", _clahe(img), flags),
                ("sector-based on local contrast", local_contrast(img, 4 * sq), flags),
                ("sector-based exhaustive", img, flags | cv2.CALIB_CB_EXHAUSTIVE), ("quads", img, None)]
    inconsistent = ""
    for name, src, fl in attempts:
        if fl is None:
            ok, corners = cv2.findChessboardCorners(src, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                                    | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FILTER_QUADS)
        else:
            ok, corners = cv2.findChessboardCornersSB(src, size, flags=fl)
        if not ok or corners is None or len(corners) != board.n_points:
            continue
        pts = corners.reshape(-1, 2).astype(np.float64)
        why = _inconsistency(pts, board)
        if why:
            inconsistent = inconsistent or f"{name}: {why}"
            continue
        if subpix:
            grid = pts.reshape(size[1], size[0], 2)
            d = min(np.min(np.linalg.norm(np.diff(grid, axis=0), axis=-1)),
                    np.min(np.linalg.norm(np.diff(grid, axis=1), axis=-1)))
            win = int(max(2, min(5, d / 3)))
            c = pts.astype(np.float32).reshape(-1, 1, 2)
            cv2.cornerSubPix(img, c, (win, win), (-1, -1),
                             (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4))
            refined = c.reshape(-1, 2).astype(np.float64)
            # keep the refinement only where it stayed near the detector's corner
            near = np.linalg.norm(refined - pts, axis=1) < 0.5 * win
            pts = np.where(near[:, None], refined, pts)
        return pts, "", name
    if inconsistent:
        return None, f"chessboard with {size[0]} x {size[1]} inner corners found but inconsistent: {inconsistent}", ""
    return None, f"chessboard with {size[0]} x {size[1]} inner corners not found", ""


def _right_handed(pts: np.ndarray, board: Board) -> np.ndarray:
    """A dot grid's points in an order that a board seen from its front can have.

    A grid can come back mirrored: a symmetric one with its rows reversed but not its columns, an
    asymmetric one with an odd number of rows with its row order reversed. No rigid pose maps the
    object points onto a mirrored order. Seen from the front, the image of the board's x and y axes
    turns the same way as the image's (x right, y down): if it does not, the order is mirrored back.
    """
    g = pts.reshape(int(board.rows), int(board.cols), 2)
    vx = np.mean(g[:, -1] - g[:, 0], axis=0)
    vy = np.mean(g[-1] - g[0], axis=0)
    if vx[0] * vy[1] - vx[1] * vy[0] < 0:
        if board.pattern == "circles":
            g = g[:, ::-1]
        elif int(board.rows) % 2 == 1:  # acircles: the mirror that maps the layout onto itself
            g = g[::-1]
    return g.reshape(-1, 2).copy()


def read_image(path) -> tuple[np.ndarray | None, str]:
    """A grey image from a file, or (None, reason)."""
    path = Path(path)
    if not path.is_file():
        return None, "file does not exist"
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        return None, "not an image OpenCV can read"
    return img, ""


def detect_views(images: Sequence[tuple[str, np.ndarray | str | Path]], board: Board, *, subpix: bool = True,
                 image_size: tuple[int, int] | None = None):
    """Detect the board in each image (name, array or path).

    Returns (views, rejected, image_size): the views where the pattern was found, a list of
    {"view": name, "reason": ...} for the others, and the common (width, height). An image of
    another size than the first readable one is rejected.
    """
    views, rejected = [], []
    size = image_size
    for name, src in images:
        if isinstance(src, (str, Path)):
            img, why = read_image(src)
            if img is None:
                rejected.append({"view": name, "reason": why})
                log.info("%s: skipped: %s", name, why)
                continue
        else:
            img = np.asarray(src)
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif (w, h) != tuple(size):
            why = f"image size {w} x {h} differs from {size[0]} x {size[1]}"
            rejected.append({"view": name, "reason": why})
            log.info("%s: skipped: %s", name, why)
            continue
        pts, why, how = detect_pattern_info(img, board, subpix=subpix)
        if pts is None:
            rejected.append({"view": name, "reason": why})
            log.info("%s: skipped: %s", name, why)
            continue
        views.append(View(name, pts, how))
    return views, rejected, size

"""The calibration board and its detection in images: chessboard corners and dot-grid centres.

``Board`` describes a planar target in OpenCV's pattern-size convention; ``detect_pattern`` finds
its feature points in one image and ``detect_views`` in a set of images, with the reason for each
image where the board was not found.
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
    """Detected feature points of one image: name, (n, 2) pixels in the board's order."""

    name: str
    points_px: np.ndarray


def _blob_detector(image_shape, img: np.ndarray | None = None) -> cv2.SimpleBlobDetector:
    p = cv2.SimpleBlobDetector_Params()
    if img is not None:
        # thresholds from just above the dots' dark to halfway to the image's median: above the
        # level of a dark background, the background's hole around the board becomes a "blob"
        # and the grid finder takes it for a dot
        dark, med = np.percentile(img, [0.2, 50])
        if med - dark > 20:
            p.minThreshold = float(dark + 0.1 * (med - dark))
            p.maxThreshold = float(dark + 0.5 * (med - dark))
            p.thresholdStep = float(max(2.0, (p.maxThreshold - p.minThreshold) / 12))
    p.filterByArea = True
    p.minArea = 6
    p.maxArea = float(image_shape[0] * image_shape[1]) / 8
    p.filterByCircularity = False
    p.filterByConvexity = True
    p.minConvexity = 0.8
    p.filterByInertia = True
    p.minInertiaRatio = 0.05
    p.minDistBetweenBlobs = 2
    return cv2.SimpleBlobDetector_create(p)


def detect_pattern(image: np.ndarray, board: Board, *, subpix: bool = True) -> tuple[np.ndarray | None, str]:
    """Find the board's feature points in one image.

    image : (h, w) or (h, w, 3) uint8
    Returns ((n, 2) pixels [px] in the board's order, "") or (None, reason).
    Chessboard: ``findChessboardCornersSB`` (normalised image, accuracy mode; exhaustive if that fails), then
    ``cornerSubPix`` with a window of a third of the smallest corner spacing (at most 5 px) when
    ``subpix``. Dots: ``findCirclesGrid`` (symmetric or asymmetric), with the clustering variant
    as a fallback; centres are the blob detector's centroids.
    """
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.size == 0:
        return None, f"not a grey or colour image (shape {img.shape})"
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    size = (int(board.cols), int(board.rows))
    if board.pattern == "chessboard":
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
        ok, corners = cv2.findChessboardCornersSB(img, size, flags=flags)
        if not ok:  # the exhaustive search is slower: only when the quick one fails
            ok, corners = cv2.findChessboardCornersSB(img, size, flags=flags | cv2.CALIB_CB_EXHAUSTIVE)
        if not ok or corners is None or len(corners) != board.n_points:
            return None, f"chessboard with {size[0]} x {size[1]} inner corners not found"
        pts = corners.reshape(-1, 2).astype(np.float64)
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
        return pts, ""
    flag = cv2.CALIB_CB_SYMMETRIC_GRID if board.pattern == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    det = _blob_detector(img.shape, img)
    kind = "symmetric" if board.pattern == "circles" else "asymmetric"
    inconsistent = False
    for extra in (0, cv2.CALIB_CB_CLUSTERING):
        try:
            ok, centers = cv2.findCirclesGrid(img, size, flags=flag | extra, blobDetector=det)
        except cv2.error:
            ok, centers = False, None
        if ok and centers is not None and len(centers) == board.n_points:
            pts = centers.reshape(-1, 2).astype(np.float64)
            if not _grid_is_smooth(pts, board):
                inconsistent = True  # a blob taken for a dot, or a dot missed: try the other grid finder
                continue
            pts = _refine_dot_centres(img, pts) if subpix else pts
            return (_right_handed(pts, board) if board.pattern == "circles" else pts), ""
    if inconsistent:
        return None, (f"{kind} dot grid of {size[0]} x {size[1]} found but not smooth (a dot mislocated or a "
                      "stray blob taken for one)")
    return None, f"{kind} dot grid of {size[0]} x {size[1]} not found"


def _grid_is_smooth(pts: np.ndarray, board: Board, tol: float = 0.25) -> bool:
    """Whether detected grid points change smoothly: every second difference along rows and
    columns (every other row for the asymmetric grid, whose rows alternate) is below ``tol`` of
    the local spacing. Lens distortion bends a grid smoothly; a mislocated dot does not."""
    g = pts.reshape(int(board.rows), int(board.cols), 2)
    checks = []
    if g.shape[1] >= 3:
        d1 = np.linalg.norm(np.diff(g, axis=1), axis=-1)
        d2 = np.linalg.norm(np.diff(g, 2, axis=1), axis=-1)
        checks.append(d2 / np.maximum(np.minimum(d1[:, 1:], d1[:, :-1]), 1e-9))
    step = 2 if board.pattern == "acircles" else 1
    for start in range(step):
        gc = g[start::step]
        if gc.shape[0] >= 3:
            d1 = np.linalg.norm(np.diff(gc, axis=0), axis=-1)
            d2 = np.linalg.norm(np.diff(gc, 2, axis=0), axis=-1)
            checks.append(d2 / np.maximum(np.minimum(d1[1:], d1[:-1]), 1e-9))
    return all(float(np.max(c)) < tol for c in checks) if checks else True


def _refine_dot_centres(img: np.ndarray, pts: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Dot centres as darkness-weighted centroids, in a disc of 0.45 x the nearest neighbour's
    distance around each (recentred ``iterations`` times). Weights are (T - I)+ with T the mean of
    the window's 10th and 90th percentiles: a symmetric blurred dot's centroid does not depend on T,
    unlike the blob detector's contour centres, which shift with lighting and blur."""
    img = img.astype(np.float64)
    h, w = img.shape
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    radius = 0.45 * d.min(axis=1)
    out = pts.copy()
    for k, (c, r) in enumerate(zip(pts, radius)):
        cur = c.copy()
        for _ in range(iterations):
            x0, x1 = int(max(0, np.floor(cur[0] - r))), int(min(w - 1, np.ceil(cur[0] + r)))
            y0, y1 = int(max(0, np.floor(cur[1] - r))), int(min(h - 1, np.ceil(cur[1] + r)))
            if x1 <= x0 or y1 <= y0:
                break
            yy, xx = np.mgrid[y0:y1 + 1, x0:x1 + 1]
            inside = (xx - cur[0]) ** 2 + (yy - cur[1]) ** 2 <= r * r
            vals = img[y0:y1 + 1, x0:x1 + 1][inside]
            if vals.size < 9:
                break
            T = 0.5 * (np.percentile(vals, 10) + np.percentile(vals, 90))
            wgt = np.maximum(T - vals, 0.0)
            if wgt.sum() <= 0:
                break
            new = np.array([(wgt * xx[inside]).sum(), (wgt * yy[inside]).sum()]) / wgt.sum()
            if np.linalg.norm(new - c) > r:  # walked off its dot: keep the detector's centre
                cur = c.copy()
                break
            cur = new
        out[k] = cur
    return out


def _right_handed(pts: np.ndarray, board: Board) -> np.ndarray:
    """A symmetric grid's points in an order that a board seen from its front can have.

    A symmetric grid can come back mirrored (rows reversed but not columns): no rigid pose maps
    the object points onto that order. Seen from the front, the image of the board's x and y axes
    turns the same way as the image's (x right, y down): if it does not, each row is reversed.
    """
    g = pts.reshape(int(board.rows), int(board.cols), 2)
    vx = np.mean(g[:, -1] - g[:, 0], axis=0)
    vy = np.mean(g[-1] - g[0], axis=0)
    if vx[0] * vy[1] - vx[1] * vy[0] < 0:
        g = g[:, ::-1]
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
        pts, why = detect_pattern(img, board, subpix=subpix)
        if pts is None:
            rejected.append({"view": name, "reason": why})
            log.info("%s: skipped: %s", name, why)
            continue
        views.append(View(name, pts))
    return views, rejected, size

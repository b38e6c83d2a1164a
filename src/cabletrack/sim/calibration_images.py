"""Synthetic calibration images: a chessboard or dot grid seen through any camera model.

Each output pixel is rendered backwards: its ray (``CameraModel.unproject``, computed once per
camera for a grid of (sub-)pixel positions) is intersected with the board plane z_B = 0 and the
board's reflectance is integrated analytically over the pixel's footprint there (box
anti-aliasing of every edge, see ``board_reflectance``); then the image is multiplied by an
uneven illumination (vignetting and a linear
gradient), blurred (Gaussian, the lens and sensor point spread) and given Gaussian read noise,
and quantised to 8 bits. Perspective and lens distortion are therefore exact, whatever the model.

The truth that comes back with each image is the projection of the board's feature points
(chessboard inner corners, dot centres) through the same camera. For dots, the projected centre
differs from the centroid of the imaged ellipse by the perspective bias (of order
(radius / distance)^2 times the tilt; Heikkila, IEEE TPAMI 22(10), 2000): keep dots small when
that matters.

Board frame B: origin at the first feature point, x along a row (``cols`` points), y along a
column (``rows`` points), z into the board (right-handed), as OpenCV's object points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from cabletrack.calibration.board import Board
from cabletrack.camera import CameraModel
from cabletrack.exchange.atomic import atomic_path, write_json
from cabletrack.geometry import R_from_rvec, T_from_Rt, invert, transform_points


@dataclass(frozen=True)
class RenderSettings:
    """How an image is degraded. Grey levels are 0..255.

    supersample : sub-samples per pixel along each axis; each sub-sample is itself anti-aliased
        analytically over its footprint (see ``board_reflectance``), so 1 is usually enough
    blur_sigma_px : Gaussian blur standard deviation [px] (0 for none)
    noise_sigma : read-noise standard deviation [grey levels]
    black, white : grey levels of the board's dark and bright parts at the image centre
    background : grey level where no board is seen
    vignetting : relative fall-off of the illumination at the image corners [1]
    gradient : relative linear illumination change across the image width [1]
    """

    supersample: int = 1
    blur_sigma_px: float = 0.7
    noise_sigma: float = 2.0
    black: float = 30.0
    white: float = 220.0
    background: float = 90.0
    vignetting: float = 0.3
    gradient: float = 0.2

    def __post_init__(self):
        if not 1 <= int(self.supersample) <= 8:
            raise ValueError(f"supersample must be 1..8, got {self.supersample}")
        if self.blur_sigma_px < 0 or self.noise_sigma < 0:
            raise ValueError("blur_sigma_px and noise_sigma must be >= 0")


@dataclass
class RenderedView:
    """One rendered image with its truth."""

    image: np.ndarray          # (height, width) uint8
    T_C_B: np.ndarray          # (4, 4) board-to-camera pose
    points_px: np.ndarray      # (n, 2) true projections of the board's feature points [px]
    valid: np.ndarray          # (n,) bool: the feature point is imageable and inside the image


_ray_cache: dict[tuple, np.ndarray] = {}


def _subpixel_rays(cam: CameraModel, ss: int) -> tuple[np.ndarray, np.ndarray]:
    key = (cam.model, cam.width, cam.height, cam.K.tobytes(), cam.dist.tobytes(), cam.theta_max, ss)
    if key not in _ray_cache:
        off = (np.arange(ss) + 0.5) / ss - 0.5
        u = (np.arange(cam.width)[:, None] + off[None, :]).ravel()
        v = (np.arange(cam.height)[:, None] + off[None, :]).ravel()
        uu, vv = np.meshgrid(u, v)  # (H ss, W ss)
        rays, ok = cam.unproject(np.stack([uu, vv], axis=-1))
        if len(_ray_cache) > 8:
            _ray_cache.clear()
        _ray_cache[key] = (rays.astype(np.float64), ok)
    return _ray_cache[key]


def _soft_sign(d, w):
    """Box-filtered sign of a signed distance d for a footprint of half-width w (linear ramp)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.clip(d / np.maximum(w, 1e-12), -1.0, 1.0)


def board_reflectance(board: Board, xy_B: np.ndarray, du=None, dv=None) -> np.ndarray:
    """Reflectance (0 dark .. 1 bright) of the board at points (..., 2) of its plane [m].

    Chessboard: (cols+1) x (rows+1) squares with corners on the feature points, inside a white
    border of ``board.margin_m``. Dots: dark discs of radius ``board.radius_m`` on white.
    Off the board: NaN (background).

    du, dv : (..., 2) board displacement per pixel step in u and v [m/px]. When given, every edge
    is anti-aliased analytically: a pixel (a unit box) whose footprint spans an edge of normal n
    over the width |n . du| + |n . dv| gets the covered fraction (linear ramp), which keeps edges
    and chessboard saddle points where they are (symmetric filter, no quantisation of the edge
    position as with point sub-samples).
    """
    x, y = xy_B[..., 0], xy_B[..., 1]
    s = board.spacing_m
    if du is None:
        wx = wy = np.zeros(x.shape)
        du = dv = np.zeros(xy_B.shape)
    else:
        wx = 0.5 * (np.abs(du[..., 0]) + np.abs(dv[..., 0]))
        wy = 0.5 * (np.abs(du[..., 1]) + np.abs(dv[..., 1]))
    x0, y0, x1, y1 = board.extent_m()
    on = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    if board.pattern == "chessboard":
        # square wave (-1)^floor(x/s), softened across each line x = k s; idem in y
        kx, ky = np.round(x / s), np.round(y / s)
        sx = np.where(kx % 2 == 0, 1.0, -1.0) * _soft_sign(x - kx * s, wx)
        sy = np.where(ky % 2 == 0, 1.0, -1.0) * _soft_sign(y - ky * s, wy)
        pattern = 0.5 - 0.5 * sx * sy
        # the checkered area is [-s, cols s] x [-s, rows s]; white border outside it (soft too)
        ix = _soft_sign(np.minimum(x + s, board.cols * s - x), wx)
        iy = _soft_sign(np.minimum(y + s, board.rows * s - y), wy)
        inside = 0.25 * (1 + ix) * (1 + iy)
        out = inside * pattern + (1 - inside)
    else:
        if board.pattern == "circles":
            cx = np.clip(np.round(x / s), 0, board.cols - 1) * s
            cy = np.clip(np.round(y / s), 0, board.rows - 1) * s
        else:  # acircles: centres ((2 j + i % 2) s, i s); the nearest is in one of two rows
            best = np.full(x.shape, np.inf)
            cx, cy = np.zeros(x.shape), np.zeros(x.shape)
            for di in (0, 1):
                row = np.clip(np.floor(y / s) + di, 0, board.rows - 1)
                col = np.clip(np.round((x / s - row % 2) / 2), 0, board.cols - 1)
                ccx, ccy = (2 * col + row % 2) * s, row * s
                d2 = (x - ccx) ** 2 + (y - ccy) ** 2
                closer = d2 < best
                best = np.where(closer, d2, best)
                cx, cy = np.where(closer, ccx, cx), np.where(closer, ccy, cy)
        ex, ey = x - cx, y - cy
        d = np.hypot(ex, ey)
        with np.errstate(invalid="ignore", divide="ignore"):
            nx, ny = np.where(d > 0, ex / d, 1.0), np.where(d > 0, ey / d, 0.0)
        w = 0.5 * (np.abs(nx * du[..., 0] + ny * du[..., 1]) + np.abs(nx * dv[..., 0] + ny * dv[..., 1]))
        out = 0.5 + 0.5 * _soft_sign(d - board.radius_m, w)
    return np.where(on, out, np.nan)


def render_view(cam: CameraModel, board: Board, T_C_B, settings: RenderSettings | None = None,
                *, seed: int | None = 0) -> RenderedView:
    """Render the board at pose ``T_C_B`` (4, 4) through ``cam`` (its own pose is ignored)."""
    st = settings or RenderSettings()
    T_C_B = np.asarray(T_C_B, dtype=float)
    if T_C_B.shape != (4, 4):
        raise ValueError(f"T_C_B must be 4x4, got shape {T_C_B.shape}")
    ss = int(st.supersample)
    rays, ok = _subpixel_rays(cam, ss)
    h, w = cam.height, cam.width
    img = np.full((h, w), float(st.background))
    # only the pixels inside the bounding box of the board's projected outline can see it
    x0, y0, x1, y1 = board.extent_m()
    t = np.linspace(0.0, 1.0, 65)
    outline = np.concatenate([np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y)]) for y in (y0, y1)]
                             + [np.column_stack([np.full_like(t, x), y0 + (y1 - y0) * t]) for x in (x0, x1)])
    ob, okb = cam.replace(T_C_W=None).project_camera(
        transform_points(T_C_B, np.column_stack([outline, np.zeros(len(outline))])))
    if okb.all():
        u0, v0 = np.floor(np.min(ob, axis=0)).astype(int) - 2
        u1, v1 = np.ceil(np.max(ob, axis=0)).astype(int) + 3
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    else:  # part of the board is outside the valid field: look everywhere
        u0, v0, u1, v1 = 0, 0, w, h
    if u1 > u0 and v1 > v0:
        rays_b = rays[v0 * ss: v1 * ss, u0 * ss: u1 * ss]
        ok_b = ok[v0 * ss: v1 * ss, u0 * ss: u1 * ss]
        T_B_C = invert(T_C_B)
        R, o = T_B_C[:3, :3], T_B_C[:3, 3]
        d = rays_b @ R.T
        with np.errstate(invalid="ignore", divide="ignore"):
            lam = -o[2] / d[..., 2]
        hit = ok_b & np.isfinite(lam) & (lam > 0)
        xy = o[:2] + np.where(hit, lam, 0.0)[..., None] * d[..., :2]
        # board displacement per pixel (central differences of the hit points), for anti-aliasing
        xy_n = np.where(hit[..., None], xy, np.nan)
        du = np.gradient(xy_n, axis=1)  # per sub-sample step: the sub-sample's own footprint
        dv = np.gradient(xy_n, axis=0)
        du = np.where(np.isfinite(du), du, 0.0)
        dv = np.where(np.isfinite(dv), dv, 0.0)
        refl = np.where(hit, board_reflectance(board, xy, du, dv), np.nan)
        level = np.where(np.isnan(refl), st.background, st.black + (st.white - st.black) * np.nan_to_num(refl))
        img[v0:v1, u0:u1] = level.reshape(v1 - v0, ss, u1 - u0, ss).mean(axis=(1, 3))
    # uneven illumination: radial vignetting and a linear gradient
    v, u = np.mgrid[0:h, 0:w]
    r2 = ((u - (w - 1) / 2) ** 2 + (v - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
    img = img * (1 - st.vignetting * r2) * (1 + st.gradient * (u / max(w - 1, 1) - 0.5))
    if st.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), st.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    if st.noise_sigma > 0:
        img = img + np.random.default_rng(seed).normal(0.0, st.noise_sigma, img.shape)
    image = np.clip(np.round(img), 0, 255).astype(np.uint8)
    pts, valid = cam.replace(T_C_W=None).project_camera(transform_points(T_C_B, board.object_points()),
                                                         within_image=True)
    return RenderedView(image=image, T_C_B=T_C_B, points_px=pts, valid=valid)


def calibration_poses(cam: CameraModel, board: Board, n: int, *, seed: int = 0, max_tilt_rad: float = 0.7,
                      size_fraction: tuple[float, float] = (0.3, 0.55), margin_px: float = 10.0,
                      max_tries: int = 5000) -> np.ndarray:
    """Board poses T_C_B (n, 4, 4) that show the whole board inside the image, spread over it.

    The board's centre is aimed at pixels drawn over the image (stratified by view), at a
    distance that makes it ``size_fraction`` of the image width, tilted up to ``max_tilt_rad``
    about random in-plane axes and turned about its normal. Every view keeps the board's outer
    border inside the image, ``margin_px`` from the edge (so the detectors can see it); after every
    100 failed placements of one view its size shrinks by 10 %.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = board.extent_m()
    centre_B = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    outline = np.array([[x, y, 0.0] for x in np.linspace(x0, x1, 9) for y in (y0, y1)]
                       + [[x, y, 0.0] for y in np.linspace(y0, y1, 9) for x in (x0, x1)])
    f = float(cam.K[0, 0])
    bw = x1 - x0
    cam0 = cam.replace(T_C_W=None)
    poses = []
    tries = fails = 0
    while len(poses) < n:
        tries += 1
        if tries > max_tries:
            raise RuntimeError(f"could not place {n} board views in the image after {max_tries} tries "
                               f"(placed {len(poses)}); make the board smaller or the size_fraction lower")
        k = len(poses)
        # stratify the target pixel over a 3x3 grid of image cells
        cell = k % 9
        gu = (cell % 3 + rng.uniform(0.1, 0.9)) / 3
        gv = (cell // 3 + rng.uniform(0.1, 0.9)) / 3
        target = np.array([gu * (cam.width - 1), gv * (cam.height - 1)])
        ray, ok = cam0.unproject(target)
        if not ok:
            continue
        # a view that keeps failing (a wide lens magnifies the board near the corners) gets smaller
        frac = rng.uniform(*size_fraction) * 0.9 ** (fails // 100)
        dist = f * bw / (frac * cam.width)
        tilt_axis = rng.normal(size=2)
        tilt_axis = np.append(tilt_axis / np.linalg.norm(tilt_axis), 0.0)
        spin = rng.uniform(-math.pi, math.pi)
        # board facing the camera: board z along the ray (away from camera), then tilt and spin
        z = ray / np.linalg.norm(ray)
        xh = np.cross([0.0, 1.0, 0.0], z)
        xh = xh / np.linalg.norm(xh)
        R_face = np.column_stack([xh, np.cross(z, xh), z])
        R = R_face @ R_from_rvec(tilt_axis * rng.uniform(0, max_tilt_rad)) @ R_from_rvec([0, 0, spin])
        # rescale the distance until the board spans the wanted fraction of the image width
        # (the local magnification of a wide-angle lens varies across the image)
        for _ in range(4):
            T = T_from_Rt(R, z * dist - R @ centre_B)
            uv, valid = cam0.project_camera(transform_points(T, outline))
            if not valid.all():
                break
            span = float(np.max(np.ptp(uv, axis=0)))
            dist *= span / (frac * cam.width)
        T = T_from_Rt(R, z * dist - R @ centre_B)
        uv, valid = cam0.project_camera(transform_points(T, outline))
        if not valid.all() or not cam0.in_image(uv, margin_px).all():
            fails += 1
            continue
        pts_C = transform_points(T, board.object_points())
        if np.any(pts_C[:, 2] <= 0.05 * dist) and cam.model == "pinhole":
            continue
        poses.append(T)
        fails = 0
    return np.array(poses)


def render_calibration_set(cam: CameraModel, board: Board, n: int, settings: RenderSettings | None = None,
                           *, seed: int = 0, **pose_options) -> list[RenderedView]:
    """``n`` rendered views of the board at poses from ``calibration_poses`` (seeded)."""
    poses = calibration_poses(cam, board, n, seed=seed, **pose_options)
    return [render_view(cam, board, T, settings, seed=seed * 1000 + i) for i, T in enumerate(poses)]


def write_calibration_set(folder, cam: CameraModel, board: Board, n: int, settings: RenderSettings | None = None,
                          *, seed: int = 0, prefix: str = "view", **pose_options) -> list:
    """Render ``n`` views and write them as PNG files in ``folder``, with ``truth.json`` beside them
    (the camera, the board, the render settings, the seed, and per image its pose T_C_B and the
    true feature points [px]): a calibration data set whose answer is known. Returns the image paths."""
    from dataclasses import asdict
    from pathlib import Path

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    st = settings or RenderSettings()
    views = render_calibration_set(cam, board, n, st, seed=seed, **pose_options)
    paths, records = [], {}
    for i, v in enumerate(views):
        p = folder / f"{prefix}{i:03d}.png"
        with atomic_path(p) as tmp:
            if not cv2.imwrite(str(tmp), v.image):
                raise OSError(f"cannot write {p}")
        paths.append(p)
        records[p.name] = {"T_C_B": v.T_C_B.tolist(), "points_px": np.where(v.valid[:, None], v.points_px, None).tolist()}
    truth = {"camera": {"name": cam.name, "model": cam.model, "image_width": cam.width, "image_height": cam.height,
                        "camera_matrix": cam.K.tolist(), "distortion_coefficients": cam.dist.tolist()},
             "board": asdict(board), "settings": asdict(st), "seed": seed, "views": records}
    write_json(folder / "truth.json", truth, indent=1, final_newline=False)
    return paths

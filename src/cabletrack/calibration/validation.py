"""How well a calibration pins the camera model down: projection differences and projection uncertainty.

``compare_projections`` maps a grid of pixels through one model to rays and back through another
(mrcal's cross-validation [1]); ``projection_uncertainty_map`` gives the 1-sigma projection
uncertainty of fixed rays across the image from a calibration's covariance [1]. Both report over
the whole image and over the grid cells where points were observed.

References
----------
[1] D. Kogan, mrcal documentation, "Cross-validation" and "Projection uncertainty", 2019-2024.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from cabletrack.calibration.intrinsic_model import projection_std
from cabletrack.camera import CameraModel
from cabletrack.geometry import R_from_rvec


def cell_centres(image_size: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    """Pixel centres (gy, gx, 2) [px] of a grid of gx x gy cells over an image (width, height)."""
    w, h = image_size
    gx, gy = grid
    return np.stack(np.meshgrid((np.arange(gx) + 0.5) * w / gx - 0.5, (np.arange(gy) + 0.5) * h / gy - 0.5), -1)


def covered_cells(observed, image_size: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    """(gy, gx) bool: the cells that hold at least one of the observed points (iterable of (n, 2) [px])."""
    w, h = image_size
    gx, gy = grid
    covered = np.zeros((gy, gx), bool)
    for pts in observed:
        pts = np.asarray(pts, float).reshape(-1, 2)
        ix = np.clip(((pts[:, 0] + 0.5) / w * gx).astype(int), 0, gx - 1)
        iy = np.clip(((pts[:, 1] + 0.5) / h * gy).astype(int), 0, gy - 1)
        covered[iy, ix] = True
    return covered


def projection_uncertainty_map(result, grid: tuple[int, int] = (32, 24)) -> dict[str, Any]:
    """1-sigma projection uncertainty [px] of fixed rays across the image (``projection_std`` on a
    grid of cell centres): median and max over the cells where points were seen, max over all.
    ``result``: an ``IntrinsicResult`` (its camera, model, covariance and observations)."""
    cam = result.camera
    uv = cell_centres(cam.image_size, grid)
    rays, ok = cam.unproject(uv)
    sig = np.where(ok, projection_std(cam, result.model, result.covariance, np.where(ok[..., None], rays, [0, 0, 1.0])),
                   np.nan)
    covered = covered_cells(result.observations.values(), cam.image_size, grid)
    sc = sig[covered & np.isfinite(sig)]
    sa = sig[np.isfinite(sig)]
    return {"median_px_covered": float(np.median(sc)) if sc.size else math.nan,
            "max_px_covered": float(np.max(sc)) if sc.size else math.nan,
            "max_px": float(np.max(sa)) if sa.size else math.nan, "grid_cells": list(grid), "std_px": sig}


def compare_projections(cam_a: CameraModel, cam_b: CameraModel, observed=(), grid: tuple[int, int] = (32, 24),
                        *, fit_rotation: bool = True):
    """Difference of two models' projections across the image [px].

    A grid of pixels is unprojected through ``cam_a`` and projected through ``cam_b``. Returns
    max and RMS of the difference over the whole grid and over the grid cells that hold
    observed points (``observed``: iterable of (n, 2) pixel arrays), and the grid itself. With
    ``fit_rotation`` the same numbers again (suffix ``_rotation_fitted``) after the rotation
    between the two camera frames that best aligns the covered cells (a principal point shift
    and a small rotation of the camera are nearly indistinguishable: mrcal's implied
    transformation), and that rotation's angle ``implied_rotation_rad``.
    """
    uv = cell_centres(cam_a.image_size, grid)
    rays, ok = cam_a.unproject(uv)
    rays = np.where(ok[..., None], rays, [0, 0, 1.0])
    covered = covered_cells(observed, cam_a.image_size, grid)

    def diff(R):
        uv_b, ok_b = cam_b.project_camera(rays @ R.T)
        return np.where(ok & ok_b, np.linalg.norm(uv_b - uv, axis=-1), np.nan)

    def stats(d, suffix):
        dc, da = d[covered & np.isfinite(d)], d[np.isfinite(d)]
        return {
            f"max_px{suffix}": float(np.max(da)) if da.size else math.nan,
            f"rms_px{suffix}": float(np.sqrt(np.mean(da ** 2))) if da.size else math.nan,
            f"max_px_covered{suffix}": float(np.max(dc)) if dc.size else math.nan,
            f"rms_px_covered{suffix}": float(np.sqrt(np.mean(dc ** 2))) if dc.size else math.nan,
        }

    d = diff(np.eye(3))
    out = {**stats(d, ""), "grid_cells": list(grid), "covered_fraction": float(covered.mean()), "difference_px": d}
    if fit_rotation and (covered & np.isfinite(d)).sum() >= 3:
        sel = covered & np.isfinite(d)

        def fun(w3):
            uv_b, ok_b = cam_b.project_camera(rays[sel] @ R_from_rvec(w3).T)
            return np.where(ok_b[:, None], uv_b - uv[sel], 1e3).ravel()

        sol = least_squares(fun, np.zeros(3), method="lm")
        d_rot = diff(R_from_rvec(sol.x))
        out.update(stats(d_rot, "_rotation_fitted"))
        out["implied_rotation_rad"] = float(np.linalg.norm(sol.x))
    return out


def worse_than(previous: CameraModel, new: CameraModel, new_views: int, new_std: dict[str, float],
               *, std_tolerance: float = 0.10) -> list[str]:
    """Why the ``new`` intrinsic calibration is worse than the ``previous`` one by its own figures
    (an empty list: it is not). previous: as read from its file (``info`` holds ``views_used`` and
    ``std`` as ``calib intrinsic`` writes them); new_views: views used; new_std: 1-sigma per
    parameter name; std_tolerance: how much larger a focal length's sigma may get [1].

    Worse: another camera (model or image size: not a comparison, a replacement), fewer views, or a
    focal length less well determined (sigma of f, fx or fy more than 1 + std_tolerance times the
    previous one). A file without these figures (written by hand) is not compared: [].
    """
    reasons = []
    if (previous.model, previous.width, previous.height) != (new.model, new.width, new.height):
        reasons.append(f"it is another camera: {previous.model} {previous.width} x {previous.height} px, "
                       f"the new result {new.model} {new.width} x {new.height} px")
    views = previous.info.get("views_used")
    if isinstance(views, list) and new_views < len(views):
        reasons.append(f"it used {len(views)} views, the new result {new_views}")
    std = previous.info.get("std")
    if isinstance(std, dict):
        for k in ("f", "fx", "fy"):
            old, s = std.get(k), new_std.get(k)
            if isinstance(old, (int, float)) and s is not None and old > 0 and s > (1 + std_tolerance) * old:
                reasons.append(f"its {k} has a sigma of {old:.3g} px, the new result {s:.3g} px")
    return reasons

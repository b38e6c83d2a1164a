"""Figures of a camera calibration: where the board was seen, the residuals, the stability across
sessions (PNG files).

Made on a ``matplotlib.figure.Figure`` (no pyplot), so no backend is chosen and a notebook's stays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cabletrack.calibration.intrinsic import IntrinsicResult
from cabletrack.calibration.stability import StabilityResult
from cabletrack.exchange.atomic import atomic_path

__all__ = ["plot_coverage", "plot_residuals", "plot_stability"]


def plot_coverage(result: IntrinsicResult, path, grid: tuple[int, int] = (32, 24)) -> Path:
    """PNG: where in the image the board's points were seen (per-cell counts and the points)."""
    w, h = result.camera.image_size
    pts = np.concatenate(list(result.observations.values()))
    fig = Figure(figsize=(8, 8 * h / w + 0.8))
    ax = fig.add_subplot(1, 1, 1)
    H, _, _ = np.histogram2d(pts[:, 1], pts[:, 0], bins=[grid[1], grid[0]], range=[[-0.5, h - 0.5], [-0.5, w - 0.5]])
    im = ax.imshow(H, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="Greens", interpolation="nearest")
    for nm, p in result.observations.items():
        ax.plot(p[:, 0], p[:, 1], ".", ms=2)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    fig.colorbar(im, ax=ax, label="points per cell", shrink=0.8)
    covered = float((H > 0).mean())
    ax.set_title(f"{result.camera.name}: coverage of {len(result.views_used)} views, {100 * covered:.0f}% of cells")
    ax.set_xlabel("x [px]")
    ax.set_ylabel("y [px]")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    return Path(path)


def plot_residuals(result: IntrinsicResult, path) -> Path:
    """PNG: residual vectors across the image (magnified) and their distribution in x and y."""
    w, h = result.camera.image_size
    pts = np.concatenate(list(result.observations.values()))
    res = np.concatenate(list(result.residuals.values()))
    fig = Figure(figsize=(13, 5))
    ax = fig.add_subplot(1, 2, 1)
    scale = 0.05 * w / max(float(np.percentile(np.linalg.norm(res, axis=1), 95)), 1e-9)
    ax.quiver(pts[:, 0], pts[:, 1], res[:, 0] * scale, res[:, 1] * scale, angles="xy", scale_units="xy", scale=1,
              width=0.002)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(f"residuals (model - detected) x {scale:.0f}; RMS {result.rms_px:.3f} px")
    ax.set_xlabel("x [px]")
    ax.set_ylabel("y [px]")
    ax2 = fig.add_subplot(1, 2, 2)
    lim = max(float(np.max(np.abs(res))), 1e-6)
    bins = np.linspace(-lim, lim, 41)
    ax2.hist(res[:, 0], bins=bins, alpha=0.6, label=f"x (std {res[:, 0].std():.3f} px)")
    ax2.hist(res[:, 1], bins=bins, alpha=0.6, label=f"y (std {res[:, 1].std():.3f} px)")
    ax2.set_xlabel("residual [px]")
    ax2.set_ylabel("points")
    ax2.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    return Path(path)


def plot_stability(result: StabilityResult, path, *, limits_px: tuple[float, float] | None = (0.35, 0.07)) -> Path:
    """PNG: max and RMS differences in x and y against housing temperature; ``limits_px`` (x, y)
    draws the maxima judged good enough (0.35 px in x, 0.07 px in y over a summer to 56 degC)."""
    fig = Figure(figsize=(9, 5))
    ax = fig.add_subplot(1, 1, 1)
    T = result.housing_temperature_c
    ax.plot(T, result.max_dx_px, "o", label="max |dx|")
    ax.plot(T, result.max_dy_px, "s", label="max |dy|")
    ax.plot(T, result.rms_dx_px, "o", mfc="none", label="RMS dx")
    ax.plot(T, result.rms_dy_px, "s", mfc="none", label="RMS dy")
    if limits_px:
        ax.axhline(limits_px[0], ls="--", c="C0", lw=0.8, label=f"{limits_px[0]} px (x)")
        ax.axhline(limits_px[1], ls="--", c="C1", lw=0.8, label=f"{limits_px[1]} px (y)")
    for t, y, s in zip(T, result.max_dx_px, result.sessions):
        ax.annotate(s, (t, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("housing temperature [degC]")
    ax.set_ylabel("projection difference from the reference [px]")
    ax.set_title(f"camera {result.info.get('camera', '')}: stability across sessions")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    return Path(path)

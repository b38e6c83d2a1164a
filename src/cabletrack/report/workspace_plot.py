"""Plot of the wrench-feasible workspace with the year's trajectory (PNG; a matplotlib Figure, no backend chosen)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import atomic_path


def plot_workspace(plant, maps: dict, trajectory_T_W_R, trajectory_feasible, path, *, sun_az_el_deg=None,
                   title: str = "") -> Path:
    """Write a PNG: the aim-pose map (sun azimuth x elevation) and the slices, with the trajectory.

    trajectory_T_W_R (n, 4, 4); trajectory_feasible (n,) bool; sun_az_el_deg (n, 2) for the aim map.
    The file is written to a temporary name and renamed, so a failure never replaces a good plot.
    """
    from matplotlib.figure import Figure

    path = Path(path)
    n_sl = len(maps["slices"])
    fig = Figure(figsize=(5.5 * (1 + n_sl), 5.0))
    axes = fig.subplots(1, 1 + n_sl, squeeze=False)[0]
    ax = axes[0]
    ax.pcolormesh(maps["az_deg"], maps["el_deg"], maps["aim_feasible"].astype(float), cmap="RdYlGn", vmin=0, vmax=1,
                  shading="nearest", alpha=0.6)
    if sun_az_el_deg is not None and len(sun_az_el_deg):
        ok = np.asarray(trajectory_feasible, bool)
        ax.plot(sun_az_el_deg[ok, 0], sun_az_el_deg[ok, 1], ",", color="k", alpha=0.5, label="year, feasible")
        if np.any(~ok):
            ax.plot(sun_az_el_deg[~ok, 0], sun_az_el_deg[~ok, 1], "x", color="r", ms=3, label="year, infeasible")
    ax.set_xlabel("sun azimuth [deg, east of north]")
    ax.set_ylabel("sun elevation [deg]")
    ax.set_title("aim poses: green = wrench-feasible")
    ax.legend(loc="upper right", fontsize=8)
    c = np.asarray(trajectory_T_W_R)[:, :3, 3]
    towers = plant.exit_points_m
    for ax, sl in zip(axes[1:], maps["slices"]):
        ax.pcolormesh(sl["X"], sl["Y"], sl["feasible"].astype(float), cmap="RdYlGn", vmin=0, vmax=1,
                      shading="nearest", alpha=0.6)
        near = np.abs(c[:, 2] - sl["z"]) < 1.5
        ax.plot(c[:, 0], c[:, 1], ",", color="0.6", alpha=0.3)
        ax.plot(c[near, 0], c[near, 1], ".", color="k", ms=1.5, label=f"year, |z - {sl['z']:.0f}| < 1.5 m")
        ax.plot(towers[:, 0], towers[:, 1], "^", color="b", label="towers")
        th = np.linspace(0, 2 * np.pi, 200)
        R = plant.mirror.outer_radius_m
        ax.plot(R * np.cos(th), R * np.sin(th), "--", color="0.4", lw=0.8, label="mirror field")
        ax.set_aspect("equal")
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
        ax.set_title(f"slice z = {sl['z']:.1f} m, axis toward C")
        ax.legend(loc="lower right", fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return path

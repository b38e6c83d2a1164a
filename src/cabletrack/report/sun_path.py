"""The sun's path over a day and the receiver's aim, as one figure (a matplotlib Figure, no backend chosen)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from cabletrack.exchange.atomic import atomic_path


def plot_sun_and_aim(times, aim_result, plant, path, title: str = "") -> Path:
    """Write a PNG: left, the sun's elevation against azimuth (trackable part bold); right, the
    receiver's centre in plan over the mirror field with its axis direction.

    times: DatetimeIndex (UTC) of the aim results; aim_result: cabletrack.optics.AimResult for every
    time (trackable or not); plant: the plant; path: output PNG.
    """
    s = aim_result.sun_vector
    az = np.degrees(np.arctan2(s[:, 0], s[:, 1])) % 360
    el = np.degrees(aim_result.elevation_rad)
    ok = aim_result.trackable
    local = times.tz_convert(plant.site.timezone)
    fig = Figure(figsize=(12, 5))
    ax1, ax2 = fig.subplots(1, 2)
    up = el > 0
    ax1.plot(az[up], el[up], ".", color="0.7", ms=3, label="sun above the horizon")
    ax1.plot(az[ok], el[ok], ".", color="tab:orange", ms=5, label="trackable")
    ax1.axhline(plant.aim.min_elevation_deg, color="tab:red", lw=0.8, ls="--",
                label=f"minimum elevation {plant.aim.min_elevation_deg:g} deg")
    hours = np.flatnonzero(up & (local.minute == 0) & (local.second == 0))
    for i in hours:
        ax1.annotate(local[i].strftime("%H"), (az[i], el[i]), textcoords="offset points", xytext=(0, 6),
                     ha="center", fontsize=7)
    ax1.set(xlabel="azimuth, east of north [deg]", ylabel="apparent elevation [deg]", xlim=(0, 360), ylim=(0, 90),
            title="sun path (local hours marked)")
    ax1.legend(loc="upper right", fontsize=8)
    ax1.grid(alpha=0.3)

    c = np.asarray(plant.mirror.curvature_center_m)
    for zone in plant.mirror.zones:
        ax2.add_patch(Circle(c[:2], zone.outer_radius_m, fill=False, color="tab:blue", lw=0.8))
    for tower in plant.towers:
        ax2.plot(*tower.base_m[:2], "ks", ms=6)
        ax2.annotate(tower.name, tower.base_m[:2], textcoords="offset points", xytext=(4, 4), fontsize=7)
    ctr = aim_result.center_m[ok]
    sc = ax2.scatter(ctr[:, 0], ctr[:, 1], c=ctr[:, 2], s=8, cmap="viridis", label="receiver centre")
    step = max(1, len(ctr) // 12)
    ax2.quiver(ctr[::step, 0], ctr[::step, 1], aim_result.axis[ok][::step, 0], aim_result.axis[ok][::step, 1],
               angles="xy", scale=8, width=0.003, color="tab:orange", label="axis toward the sun (plan)")
    fig.colorbar(sc, ax=ax2, label="receiver centre height [m]")
    ax2.set(xlabel="east [m]", ylabel="north [m]", aspect="equal", title="receiver centre in plan, field zones, towers")
    ax2.legend(loc="lower left", fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle(title or f"{plant.name}: sun and aim, {local[0].strftime('%Y-%m-%d')}")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return path

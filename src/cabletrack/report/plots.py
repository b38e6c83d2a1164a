"""Figures of a simulated day: each function returns a matplotlib Figure.

Inputs are ``cabletrack.sim.runner.DayResult`` records (closed loop, and optionally the open loop on
the same seed drawn beside it) and the nominal plant. Times are drawn in the site's local time [h].
"""

from __future__ import annotations

import base64
import io

import numpy as np
from matplotlib.figure import Figure  # not pyplot: no backend is chosen, a notebook's stays as it was

CLOSED, OPEN = "#1f77b4", "#d62728"


def png_base64(fig, dpi: int = 90) -> str:
    """The figure as a base64 PNG string (for an <img src="data:image/png;base64,...">); closes it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def local_hours(result, plant) -> np.ndarray:
    """(n,) local clock time of each step [h] (may exceed 24 after midnight)."""
    t = result.times.tz_convert(plant.site.timezone)
    if len(t) == 0:
        return np.zeros(0)
    day0 = t[0].normalize()
    return ((t - day0).total_seconds() / 3600.0).to_numpy()


def shade_faults(ax, result, plant) -> None:
    """Shade the fault windows of a run (settings['faults']) on an axis over local hours, labelled."""
    h = local_hours(result, plant)
    if len(h) == 0:
        return
    colors = {"camera-lost": "tab:orange", "gust": "tab:cyan", "led-dead": "tab:gray", "bad-measurements": "tab:red"}
    for f in result.settings.get("faults", []):
        a = h[0] + f["start_s"] / 3600.0
        b = min(h[-1], a + (f["duration_s"] if np.isfinite(f["duration_s"]) else 1e9) / 3600.0)
        ax.axvspan(a, max(b, a + 0.01), color=colors.get(f["kind"], "k"), alpha=0.15, lw=0)
        ax.text(a, ax.get_ylim()[1], f["kind"], fontsize=7, va="top", rotation=90, color=colors.get(f["kind"], "k"))


def _tracking(result):
    a = result.arrays
    return (a["mode"] == "track") & ~a["rate_limited"]


def fig_sun_path(result, plant):
    """Sun elevation and azimuth over the run, trackable times shaded."""
    a = result.arrays
    h = local_hours(result, plant)
    ax_ = a["target_axis"]
    el = np.degrees(np.arcsin(np.clip(ax_[:, 2], -1, 1)))
    az = np.degrees(np.arctan2(ax_[:, 0], ax_[:, 1])) % 360
    fig = Figure(figsize=(11, 3.6))
    a1, a2 = fig.subplots(1, 2)
    a1.plot(h, el, color="orange", label="elevation")
    a1b = a1.twinx()
    a1b.plot(h, az, color="gray", ls="--", label="azimuth")
    a1.fill_between(h, 0, 90, where=a["trackable"], color="gold", alpha=0.15, label="trackable")
    a1.set_xlabel("local time [h]")
    a1.set_ylabel("elevation [deg]")
    a1b.set_ylabel("azimuth east of north [deg]")
    a1.set_ylim(0, 90)
    a1.legend(loc="upper left", fontsize=8)
    a1.set_title("sun")
    tr = a["trackable"]
    a2.plot(a["target_center_m"][tr, 0], a["target_center_m"][tr, 1], color="orange", label="target centre")
    a2.plot(a["true_center_m"][:, 0], a["true_center_m"][:, 1], color=CLOSED, lw=0.8, label="true centre")
    th = np.linspace(0, 2 * np.pi, 200)
    R = plant.mirror.outer_radius_m
    a2.plot(R * np.cos(th), R * np.sin(th), color="k", lw=0.8, label="mirror field")
    a2.set_aspect("equal")
    a2.set_xlabel("x east [m]")
    a2.set_ylabel("y north [m]")
    a2.legend(fontsize=8)
    a2.set_title("receiver in plan")
    fig.tight_layout()
    return fig


def fig_plant_3d(result, plant):
    """3D view: towers, cables at three instants, the receiver's trajectory, the field's rim, the box."""
    a = result.arrays
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot(111, projection="3d")
    for t in plant.towers:
        b = np.asarray(t.base_m)
        ax.plot([b[0]] * 2, [b[1]] * 2, [b[2], b[2] + t.height_m], color="dimgray", lw=3)
    E = plant.exit_points_m
    ax.scatter(E[:, 0], E[:, 1], E[:, 2], color="k", s=10)
    th = np.linspace(0, 2 * np.pi, 100)
    R = plant.mirror.outer_radius_m
    ax.plot(R * np.cos(th), R * np.sin(th), np.zeros_like(th), color="silver")
    lo, hi = np.array(plant.workspace.min_m), np.array(plant.workspace.max_m)
    for z in (lo[2], hi[2]):
        ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], [z] * 5,
                color="lightgray", lw=0.6)
    trk = np.flatnonzero(_tracking(result))
    ax.plot(*a["true_center_m"].T, color=CLOSED, lw=1.2, label="receiver centre (true)")
    if len(trk):
        picks = trk[[0, len(trk) // 2, -1]]
        attach = plant.attachment_points_m
        for k, col in zip(picks, ("tab:orange", "tab:red", "tab:purple")):
            from cabletrack.optics.aim import pose_from_center_axis

            T = pose_from_center_axis(a["true_center_m"][k], a["true_axis"][k])
            B = attach @ T[:3, :3].T + T[:3, 3]
            for e, b in zip(E, B):
                ax.plot([e[0], b[0]], [e[1], b[1]], [e[2], b[2]], color=col, lw=0.6)
            c, s = a["true_center_m"][k], a["true_axis"][k] * plant.receiver.length_m / 2
            ax.plot([c[0] - s[0], c[0] + s[0]], [c[1] - s[1], c[1] + s[1]], [c[2] - s[2], c[2] + s[2]],
                    color=col, lw=4, label=f"receiver and cables, step {k}")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"{plant.name}: plant and the day's trajectory")
    return fig


def fig_cables(result, plant):
    """Commanded cable lengths and true tensions over the run, with the tension bounds."""
    a = result.arrays
    h = local_hours(result, plant)
    fig = Figure(figsize=(11, 6))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    names = [c.name for c in plant.cables]
    for i, n in enumerate(names):
        a1.plot(h, a["lengths_m"][:, i], lw=0.9, label=n)
        a2.plot(h, a["tensions_n"][:, i] / 1e3, lw=0.9, label=n)
    for v in (plant.cable.length_min_m, plant.cable.length_max_m):
        a1.axhline(v, color="k", ls=":", lw=0.8)
    for v in (plant.cable.tension_min_n, plant.cable.tension_max_n):
        a2.axhline(v / 1e3, color="k", ls=":", lw=0.8)
    a1.set_ylabel("unstretched length [m]")
    a2.set_ylabel("true tension [kN]")
    a2.set_xlabel("local time [h]")
    a1.legend(ncol=4, fontsize=7)
    a1.set_title("cables (dotted: drum range and tension bounds)")
    fig.tight_layout()
    return fig


def fig_errors(closed, plant, opened=None):
    """Position error (with the tolerance line) and axis error over the run; open loop beside."""
    tol = closed.settings["controller"]["position_tolerance_m"]
    fig = Figure(figsize=(11, 6))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for r, col, lab in ((opened, OPEN, "open loop"), (closed, CLOSED, "closed loop")):
        if r is None:
            continue
        h = local_hours(r, plant)
        m = _tracking(r)
        a1.plot(h[m], r.arrays["position_error_m"][m] * 1e3, ".", ms=1.5, color=col, label=lab)
        a2.plot(h[m], r.arrays["axis_error_rad"][m] * 1e3, ".", ms=1.5, color=col, label=lab)
    a1.axhline(tol * 1e3, color="k", ls="--", lw=1, label=f"requirement {tol * 1e3:.0f} mm")
    a1.axhline(15, color="gray", ls=":", lw=1, label="aim 15 mm")
    shade_faults(a1, closed, plant)
    shade_faults(a2, closed, plant)
    a1.set_ylabel("position error [mm]")
    a2.set_ylabel("axis error [mrad]")
    a2.set_xlabel("local time [h]")
    a1.legend(fontsize=8, markerscale=6)
    a1.set_title("true receiver vs target while tracking")
    fig.tight_layout()
    return fig


def fig_measurement(result, plant):
    """Measurement error (|measured - true| centre) over the run with the 10 mm line, and its sigma."""
    a = result.arrays
    tol = result.settings["controller"]["measurement_tolerance_m"]
    h = local_hours(result, plant)
    fig = Figure(figsize=(11, 3.4))
    ax = fig.subplots()
    good = a["meas_valid"] & ~a["meas_bad"]
    ax.plot(h[good], a["measurement_error_m"][good] * 1e3, ".", ms=1.5, color=CLOSED, label="measurement error")
    ax.plot(h[good], a["meas_sigma_m"][good] * 1e3, "-", lw=0.6, color="gray", label="reported sigma (largest axis)")
    bad = a["meas_bad"]
    if bad.any():
        top = 2.9 * tol * 1e3
        ax.plot(h[bad], np.minimum(a["measurement_error_m"][bad] * 1e3, top), "x", color=OPEN, ms=4,
                label=f"injected bad poses (drawn at {top:.0f} mm or below)")
    inv = (~a["meas_valid"]) & (a["mode"] == "track")
    if inv.any():
        ax.plot(h[inv], np.zeros(inv.sum()), "|", color="k", ms=8, label="no valid pose")
    ax.axhline(tol * 1e3, color="k", ls="--", lw=1, label=f"requirement {tol * 1e3:.0f} mm")
    ax.set_ylim(0, max(3 * tol * 1e3, 1))
    shade_faults(ax, result, plant)
    ax.set_ylabel("[mm]")
    ax.set_xlabel("local time [h]")
    ax.legend(fontsize=8, markerscale=4, ncol=3)
    ax.set_title("pose measurement")
    fig.tight_layout()
    return fig


def fig_histograms(closed, plant, opened=None):
    """Histograms of the position error (closed vs open loop) and of the measurement error."""
    tol = closed.settings["controller"]["position_tolerance_m"]
    fig = Figure(figsize=(11, 3.6))
    a1, a2 = fig.subplots(1, 2)
    for r, col, lab in ((opened, OPEN, "open loop"), (closed, CLOSED, "closed loop")):
        if r is None:
            continue
        e = r.arrays["position_error_m"][_tracking(r)] * 1e3
        e = e[np.isfinite(e)]
        if len(e):
            a1.hist(e, bins=60, color=col, alpha=0.6, label=f"{lab}: p95 {np.percentile(e, 95):.1f} mm")
    a1.axvline(tol * 1e3, color="k", ls="--")
    a1.set_xlabel("position error [mm]")
    a1.set_ylabel("steps")
    a1.legend(fontsize=8)
    a = closed.arrays
    me = a["measurement_error_m"][a["meas_valid"] & ~a["meas_bad"]] * 1e3
    me = me[np.isfinite(me)]
    if len(me):
        a2.hist(me, bins=60, color=CLOSED, alpha=0.7, label=f"p95 {np.percentile(me, 95):.1f} mm")
    a2.axvline(closed.settings["controller"]["measurement_tolerance_m"] * 1e3, color="k", ls="--")
    a2.set_xlabel("measurement error [mm]")
    a2.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig_environment(result, plant):
    """Wind speed (and the design wind), drag on the receiver and the cables' temperature."""
    a = result.arrays
    h = local_hours(result, plant)
    fig = Figure(figsize=(11, 3.2))
    a1 = fig.subplots()
    a1.plot(h, np.linalg.norm(a["wind_m_s"], axis=1), lw=0.6, color="teal", label="wind speed [m/s]")
    a1.axhline(plant.site.design_wind_m_s, color="teal", ls="--", lw=1, label="design wind (stow)")
    a1.plot(h, np.linalg.norm(a["wind_force_n"], axis=1) / 10, lw=0.6, color="purple", label="drag / 10 [N]")
    a1.set_xlabel("local time [h]")
    a2 = a1.twinx()
    a2.plot(h, a["cable_temperature_c"], color="firebrick", lw=1, label="cable temperature [C]")
    a2.set_ylabel("[degC]")
    a1.legend(fontsize=8, loc="upper left")
    a2.legend(fontsize=8, loc="upper right")
    a1.set_title("wind and temperature")
    fig.tight_layout()
    return fig

"""Figures of the bench's run (``cabletrack lab run``): the tube measured against its set poses over
the tripod settings, and the cameras' agreement with the survey (PNG files).

Made on a ``matplotlib.figure.Figure`` (no pyplot), so no backend is chosen and a notebook's stays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cabletrack.exchange.atomic import atomic_path

__all__ = ["fig_lab_poses", "plot_lab_poses"]


def fig_lab_poses(rows: list, agreement=None) -> Figure:
    """Set and measured azimuth/elevation of the tube's axis, the axis and centre errors with their
    3-sigma bars per setting, and (with ``agreement``, ``calibration.survey.SurveyAgreement``) the
    survey's residuals per camera [px, mm]. ``rows``: ``sim.lab.run_bench``'s rows."""
    ok = [r for r in rows if r.get("valid")]
    bad = [r for r in rows if not r.get("valid")]
    n_panels = 3 if agreement is not None else 2
    fig = Figure(figsize=(5.2 * n_panels, 4.6))
    ax = fig.add_subplot(1, n_panels, 1)
    ax.plot([r["set_azimuth_deg"] for r in rows], [r["set_elevation_deg"] for r in rows], "o", mfc="none", ms=9,
            label="set (tripod)")
    if ok:
        ax.plot([r["azimuth_deg"] for r in ok], [r["elevation_deg"] for r in ok], "+", ms=9, mew=1.5,
                label="measured (tube)")
    for r in bad:
        ax.plot(r["set_azimuth_deg"], r["set_elevation_deg"], "x", color="red", ms=9)
    for r in rows:
        ax.annotate(r["setting"], (r["set_azimuth_deg"], r["set_elevation_deg"]), fontsize=7,
                    xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("axis azimuth [deg, east of north]")
    ax.set_ylabel("axis elevation [deg]")
    ax.set_title("tube axis: set and measured" + (f" ({len(bad)} not measured, red)" if bad else ""))
    ax.legend(fontsize=8)
    ax2 = fig.add_subplot(1, n_panels, 2)
    x = np.arange(len(ok))
    if ok:
        ea = np.array([r["axis_error_mrad"] for r in ok])
        ec = np.array([r["centre_error_mm"] for r in ok])
        ax2.errorbar(x - 0.1, ea, yerr=3 * np.array([r["axis_sigma_mrad"] for r in ok]), fmt="o", capsize=3,
                     label="axis [mrad]")
        ax2.errorbar(x + 0.1, ec, yerr=3 * np.array([r["centre_sigma_mm"] for r in ok]), fmt="s", capsize=3,
                     label="centre [mm]")
        ax2.set_xticks(x)
        ax2.set_xticklabels([r["setting"] for r in ok], rotation=45, fontsize=7)
    ax2.axhline(1.0, color="grey", lw=0.8, ls="--")
    ax2.set_ylim(bottom=0)
    ax2.set_ylabel("error against the set pose (bars: 3 sigma predicted)")
    ax2.set_title("tube errors per setting")
    ax2.legend(fontsize=8)
    if agreement is not None:
        ax3 = fig.add_subplot(1, n_panels, 3)
        names = list(agreement.per_camera)
        px = [agreement.per_camera[n]["rms_px"] for n in names]
        mm = [agreement.per_camera[n]["rms_mm"] for n in names]
        xx = np.arange(len(names))
        ax3.bar(xx - 0.2, px, 0.4, label="rms [px]")
        ax3.bar(xx + 0.2, mm, 0.4, label="rms [mm]")
        ax3.set_xticks(xx)
        ax3.set_xticklabels([f"{n}\n({agreement.per_camera[n]['n']} targets)" for n in names], fontsize=8)
        ax3.set_title(f"cameras against the survey (targets' rms {agreement.target_rms_mm:.2f} mm)")
        ax3.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_lab_poses(rows: list, path, agreement=None) -> Path:
    """PNG of :func:`fig_lab_poses`."""
    fig = fig_lab_poses(rows, agreement)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    return Path(path)

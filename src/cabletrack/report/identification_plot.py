"""The robot's self-calibration at a glance (``cabletrack cdpr identify --plot id.png``): each group of
parameters per cable or tower, the estimate with its 2-sigma bar against the prior's band, and the
twin's true values where the samples came from a simulation; the last panel the errors in sigmas.

Made on a ``matplotlib.figure.Figure`` (no pyplot), so no backend is chosen and a notebook's stays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cabletrack.exchange.atomic import atomic_path

__all__ = ["fig_identification", "plot_identification"]

# (parameter prefix, panel title, scale to the shown unit, unit)
_GROUPS = (("exit_", "exit points (x, y, z)", 1e3, "mm"), ("ea[", "EA", 1e2, "%"),
           ("offset[", "length offsets", 1e3, "mm"), ("drum[", "drum radii", 1e2, "%"),
           ("tower[", "tower stiffness", 1e2, "%"))


def fig_identification(record: dict) -> Figure:
    """``record``: ``cdpr identify``'s result (its ``parameters`` rows: name, estimate, sigma,
    prior_sigma, and true / error_sigmas with --simulation)."""
    rows = record["parameters"]
    has_truth = any(q.get("true") is not None for q in rows)
    fig = Figure(figsize=(15, 8.2))
    title = f"{record.get('plant', '')}: identified robot ({record.get('kinematics')}, towers {record.get('towers')})"
    info = record.get("info") or {}
    if info:
        title += f"; {info.get('n_samples')} samples, rms {info.get('rms_mm', float('nan')):.2f} mm"
    fig.suptitle(title)
    for k, (prefix, name, scale, unit) in enumerate(_GROUPS):
        ax = fig.add_subplot(2, 3, k + 1)
        group = [q for q in rows if q["name"].startswith(prefix)]
        if not group:
            ax.set_title(f"{name}: not in the model")
            ax.set_axis_off()
            continue
        x = np.arange(len(group))
        est = scale * np.array([q["estimate"] for q in group])
        sig = scale * np.array([q["sigma"] for q in group])
        prior = scale * np.array([q["prior_sigma"] for q in group])
        ax.fill_between(x, -2 * prior, 2 * prior, step="mid", color="0.92", label="prior (2 sigma)")
        ax.errorbar(x, est, yerr=2 * sig, fmt="o", ms=4, capsize=2, label="estimate (2 sigma)")
        if has_truth:
            tr = [np.nan if q.get("true") is None else scale * q["true"] for q in group]
            ax.plot(x, tr, "x", color="C3", ms=6, label="true (twin)")
        ax.axhline(0, color="0.5", lw=0.6)
        ax.set_xticks(x)
        ax.set_xticklabels([q["name"].replace(prefix, "").strip("[]") if prefix != "exit_"
                            else q["name"].replace("exit_", "") for q in group], rotation=90, fontsize=6)
        ax.set_ylabel(f"[{unit}] from the plant file")
        ax.set_title(name)
        if k == 0:
            ax.legend(fontsize=7)
    ax = fig.add_subplot(2, 3, 6)
    if has_truth:
        z = np.array([q["error_sigmas"] for q in rows if q.get("error_sigmas") is not None], float)
        ax.hist(z, bins=np.arange(-4, 4.25, 0.25), color="C0")
        for v in (-3, 3):
            ax.axvline(v, color="C3", lw=0.8)
        ax.set_xlabel("(estimate - true) / sigma")
        ax.set_title(f"errors in sigmas: {np.mean(np.abs(z) <= 1):.0%} / {np.mean(np.abs(z) <= 2):.0%} / "
                     f"{np.mean(np.abs(z) <= 3):.0%} within 1 / 2 / 3")
    else:
        ratio = np.array([q["sigma"] / q["prior_sigma"] for q in rows if q["prior_sigma"] > 0])
        ax.hist(ratio, bins=np.linspace(0, 1.05, 22), color="C0")
        ax.axvline(0.5, color="C3", lw=0.8)
        ax.set_xlabel("sigma / prior sigma (below 0.5: determined by the data)")
        ax.set_title(f"what the data determine: {np.sum(ratio < 0.5)} of {len(ratio)} parameters")
    fig.tight_layout()
    return fig


def plot_identification(record: dict, path) -> Path:
    """PNG of :func:`fig_identification`."""
    fig = fig_identification(record)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    return Path(path)

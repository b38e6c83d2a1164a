"""The figure of a pose accuracy study (``cabletrack.sim.accuracy``): errors against height, plan view.

Built on ``matplotlib.figure.Figure`` without pyplot: a Figure saves itself without a backend, so
the caller's backend (a notebook's) is left alone.
"""

from __future__ import annotations

from matplotlib.figure import Figure

from cabletrack.sim.accuracy import AccuracyStudy


def accuracy_figure(studies, title: str = "") -> Figure:
    """One row per study (an AccuracyStudy or a dict name -> AccuracyStudy): position error and its
    CRB against height [mm], and a plan view coloured by position error (invalid poses as red x)."""
    if isinstance(studies, AccuracyStudy):
        studies = {"": studies}
    fig = Figure(figsize=(11, 4.5 * len(studies)))
    axes = fig.subplots(len(studies), 2, squeeze=False)
    for ax, (name, study) in zip(axes, studies.items()):
        P = study.T_W_R_true[:, :3, 3]
        v = study.valid
        ax[0].scatter(P[v, 2], 1e3 * study.position_error_m[v], s=6, label="error")
        ax[0].scatter(P[v, 2], 1e3 * study.crb_position_m[v], s=6, label="CRB (1 sigma, 3D)")
        ax[0].set_xlabel("receiver centre height z [m]")
        ax[0].set_ylabel("position [mm]")
        ax[0].set_title(name)
        ax[0].legend()
        sc = ax[1].scatter(P[v, 0], P[v, 1], c=1e3 * study.position_error_m[v], s=12, cmap="viridis")
        if (~v).any():
            ax[1].scatter(P[~v, 0], P[~v, 1], marker="x", c="r", s=20, label="invalid")
            ax[1].legend()
        fig.colorbar(sc, ax=ax[1], label="position error [mm]")
        ax[1].set_xlabel("x (east) [m]")
        ax[1].set_ylabel("y (north) [m]")
        ax[1].set_aspect("equal")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_accuracy(studies, path, title: str = "") -> None:
    """``accuracy_figure`` saved as a PNG at ``path`` (110 dpi)."""
    accuracy_figure(studies, title).savefig(path, dpi=110)

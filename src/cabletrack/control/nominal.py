"""The controller's nominal model of the plant: the one place that chooses it.

The runner, the twin (its homing lengths) and :class:`~cabletrack.control.TrackingController`'s
default all take their nominal model from :func:`nominal_model`. The model itself is cdpr's
(:class:`cabletrack.cdpr.CableRobotModel`, the :class:`cabletrack.cdpr.RobotModel` interface);
what is chosen here is its cable model and the margin the plan keeps above tension_min.
"""

from __future__ import annotations

from cabletrack.cdpr.model import KINEMATICS, CableRobotModel


def nominal_model(plant, kinematics: str = "catenary", *, towers: str = "rigid") -> CableRobotModel:
    """The controller's nominal model of a plant: cdpr's cable robot with the plant file's rope in the
    cable model ``kinematics`` ('catenary', the product's, or 'straight': straight elastic cables with
    pulleys, no sag), its tensions planned at least ``tension_min`` above ``tension_min`` (margin =
    tension_min: at mosaic-30m, 500 N). Measured on the twin at mosaic-30m with the default errors:
    without the margin the distribution holds the low-sun poses' slack-side cables at exactly
    tension_min and the true ones sit 100 to 260 N below it. Where the margin cannot be kept (with
    the first layout's 12 m lower exits, about 10 minutes of the December 21 afternoon) the plan
    falls back to the plant's own bounds rather than declaring the pose unsafe. towers: 'rigid' (the
    default, the figures of docs/simulation.md) or 'compliant' (the plant file's tower structures in
    the IK and FK: cdpr.supports)."""
    if kinematics not in KINEMATICS:
        raise ValueError(f"kinematics must be one of {tuple(KINEMATICS)}, got {kinematics!r}")
    return CableRobotModel(plant, kinematics=kinematics, tension_margin_n=plant.cable.tension_min_n, towers=towers)


def home_lengths(plant, kinematics: str = "catenary", *, towers: str = "rigid"):
    """The drums' lengths at homing (m,) [m]: the nominal model's unstretched lengths at the stow pose,
    where the plant homes its winches (with no wind). The twin's drum radius errors grow from them,
    and the self-calibration's drum parameters are referred to them (cdpr.identify)."""
    import numpy as np

    from .safety import stow_pose

    r = nominal_model(plant, kinematics, towers=towers).ik(stow_pose(plant), np.zeros(3))
    return np.asarray(r.unstretched_lengths, float)

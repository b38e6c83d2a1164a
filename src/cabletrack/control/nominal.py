"""The controller's nominal model of the plant: the one place that chooses it.

The runner, the twin (its homing lengths) and :class:`~cabletrack.control.TrackingController`'s
default all take their nominal model from :func:`nominal_model`; an identified robot (a `cdpr
identify -o` file) becomes the controller's model through :func:`identified_model_from_file`. The model itself is cdpr's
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


def identified_model_from_file(plant, path, *, home_lengths_m=None):
    """The controller's model of the robot identified in ``path`` (``cdpr identify -o``: read and
    checked by ``cdpr.identification_file.read_identification``), with the file's cable and tower
    models; home_lengths_m: the winches' homing lengths (default :func:`home_lengths` for those
    models). Returns (model, the read file); ValueError says what is wrong with the file."""
    from cabletrack.cdpr.identification_file import read_identification
    from cabletrack.cdpr.identify import identified_model

    f = read_identification(path, plant)
    home = home_lengths(plant, f.kinematics, towers=f.towers) if home_lengths_m is None else home_lengths_m
    return identified_model(plant, f.identification, kinematics=f.kinematics, towers=f.towers,
                            home_lengths_m=home), f

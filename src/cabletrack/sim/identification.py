"""The twin's side of the robot's self-calibration: samples from a simulated day, and the true values.

``samples_from_run`` takes a ``simulate`` run's arrays (``runner.ARRAYS``: the measured poses with
their covariance, the commanded lengths, the load cells' tensions, the cables' temperature) at the
steps where the receiver tracked (or was on the calibration sweep before the day) with a valid
measurement, its cables in equilibrium (quasi-static, as the twin) and its load cells read,
every ``every``-th of them; the sweep's steps and the day's are thinned separately. ``true_parameters`` is the same run's true plant (drawn again
from the run's seed, ``twin.twin_world``) as the parameter vector of ``cdpr.identify``, with its
cameras' calibration errors (``true_camera_errors``) where the fit has them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from cabletrack.cdpr.identify import Samples
from cabletrack.control.nominal import home_lengths
from cabletrack.geometry import R_from_rvec

from .twin import TwinErrors, WindSpec, twin_world

__all__ = ["samples_from_run", "run_models", "true_parameters", "parameters_of", "true_camera_errors"]


def run_models(settings: dict) -> tuple[str, str, str]:
    """(kinematics, true towers, nominal towers) of a run's settings (summary.json's ``settings``)."""
    kin = "straight" if str(settings.get("kinematics", "")).startswith("straight") else "catenary"
    towers = settings.get("towers") or {}
    return kin, towers.get("true", "rigid"), towers.get("nominal", "rigid")


def samples_from_run(plant, arrays: dict, settings: dict, *, every: int = 1, max_samples: int | None = None,
                     max_calibration_samples: int | None = 200):
    """Samples (cdpr.identify.Samples) and their times' indices from a simulated run's arrays.

    every: take every n-th usable step; max_samples: thin the day's steps further to at most this many
    (evenly); max_calibration_samples: the same for the calibration sweep's steps (mode 'calib').
    """
    a = arrays
    need = ("meas_rotvec_rad", "meas_covariance", "tensions_measured_n")
    missing = [k for k in need if k not in a]
    if missing:
        raise ValueError(f"the run's arrays lack {missing}: simulate it again with this version")
    ok = (a["meas_valid"] & ~a["meas_bad"] & np.isin(a["mode"], ("track", "calib")) & a["fk_converged"]
          & np.all(np.isfinite(a["tensions_measured_n"]), axis=1) & np.all(a["tensions_measured_n"] > 0, axis=1)
          & np.all(np.isfinite(a["meas_covariance"].reshape(len(a["mode"]), -1)), axis=1))
    parts = []
    for phase, cap in (("calib", max_calibration_samples), ("track", max_samples)):
        idx = np.flatnonzero(ok & (a["mode"] == phase))[::max(int(every), 1)]
        if cap is not None and len(idx) > cap:
            idx = idx[np.linspace(0, len(idx) - 1, cap).round().astype(int)]
        parts.append(idx)
    idx = np.concatenate(parts)
    if len(idx) == 0:
        raise ValueError("the run has no usable step (tracking, a valid measurement, load cells read)")
    T = np.tile(np.eye(4), (len(idx), 1, 1))
    T[:, :3, :3] = R_from_rvec(a["meas_rotvec_rad"][idx])
    T[:, :3, 3] = a["meas_center_m"][idx]
    kin, true_towers, _ = run_models(settings)
    # the winches were homed at the stow pose (twin.TruePlant: the nominal model with the true towers' kind)
    home = home_lengths(plant, kin, towers=true_towers)
    # the lengths the plant settled on (after the winches' tension loop); older runs have the step's command
    lengths = a["lengths_settled_m"] if "lengths_settled_m" in a else a["lengths_m"]
    return Samples(T, lengths[idx], a["tensions_measured_n"][idx], np.asarray(home, float),
                   pose_covariance=a["meas_covariance"][idx], temperature_c=a["cable_temperature_c"][idx]), idx


def true_camera_errors(true) -> np.ndarray:
    """A TruePlant's cameras' calibration errors (6 c,) as ``cdpr.identify.PoseErrors.cameras``'
    parameters: per camera the turn from the calibrated to the true orientation (in C, about its
    centre) [rad] and the true centre minus the calibrated one [m]."""
    from cabletrack.geometry import rvec_from_R

    out = []
    for Tc, Tt in zip(true.camera_T_C_W_calibrated, true.camera_T_C_W):
        centre = lambda T: -T[:3, :3].T @ T[:3, 3]  # noqa: E731
        out.append(np.concatenate([rvec_from_R(Tt[:3, :3] @ Tc[:3, :3].T), centre(Tt) - centre(Tc)]))
    return np.concatenate(out) if out else np.zeros(0)


def true_parameters(plant, settings: dict, times, *, camera_errors: bool = False) -> tuple[np.ndarray, object]:
    """The run's true plant as cdpr.identify's parameter vector (tower stiffness only where the true
    towers are compliant; the cameras' errors at the end with camera_errors) and the TruePlant."""
    kin, towers, _ = run_models(settings)
    world = twin_world(plant, pd.DatetimeIndex(times[:2]), int(settings["seed"]),
                       errors=TwinErrors(**settings["errors"]), wind=WindSpec(**settings["wind"]),
                       kinematics=kin, towers=towers)
    return parameters_of(plant, world.true, towers, camera_errors=camera_errors), world.true


def parameters_of(plant, true, towers: str, *, camera_errors: bool = False) -> np.ndarray:
    """A twin's TruePlant as cdpr.identify's parameter vector against the plant file (towers:
    'compliant' adds the stiffness of each tower with a structure; camera_errors: the cameras' at
    the end)."""
    x = np.zeros((len(plant.cables), 7))
    x[:, :3] = true.exit_offsets_m
    x[:, 3] = true.ea_n / plant.cable.ea_n - 1
    x[:, 4] = true.linear_mass_kg_per_m / plant.cable.linear_mass_kg_per_m - 1
    x[:, 5] = true.homing_offset_m
    x[:, 6] = true.drum_radius_m / plant.winch.drum_radius_m - 1
    extra = (true.tower_stiffness - 1)[[i for i, t in enumerate(plant.towers) if t.structure is not None]] \
        if towers == "compliant" else np.zeros(0)
    cams = true_camera_errors(true) if camera_errors else np.zeros(0)
    return np.concatenate([x.ravel(), extra, cams])

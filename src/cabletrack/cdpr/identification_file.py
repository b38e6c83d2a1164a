"""The identification file read back: what `cdpr identify -o id.json` wrote, as the controller's model.

A commissioning engineer identifies the robot once (a day of tracking with the excitation and a
calibration sweep, docs/cdpr.md) and then runs the tracker with the identified model: `simulate
--model id.json` on the twin, `cabletrack run --model id.json` (``[identification] model``) on the
plant (``control.nominal.identified_model_from_file`` makes the model). The file holds the plant's name, the cable and tower models of the fit, one row per parameter
(name, unit, estimate, sigma, prior_sigma) and the covariance; :func:`read_identification` checks
that it is this plant's (its cables, its towers) before anything uses it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .identify import Identification, parameter_names

__all__ = ["IdentificationFile", "identification_record", "read_identification"]


@dataclass(frozen=True)
class IdentificationFile:
    """A read identification file: the Identification, its cable model (kinematics), its towers
    ('rigid' or 'compliant') and the path it came from."""

    identification: Identification
    kinematics: str
    towers: str
    path: Path


def identification_record(plant, ident: Identification, kinematics: str, towers: str) -> dict:
    """The file's content (JSON-able but for numpy arrays: write it through ``cli.common._jsonable``
    or ``.tolist()``): the plant, the cable and tower models, one row per parameter (name, unit,
    estimate, sigma, prior_sigma), the identified robot in physical units (exit points [m], EA [N],
    rope mass [kg/m], length offsets [m], drum radii [m], the towers' stiffness scale), the weak
    combinations, the fit's info and the covariance."""
    m = len(plant.cables)
    x = ident.cable_parameters(m)
    rows = [{"name": n, "unit": u, "estimate": float(e), "sigma": float(sg), "prior_sigma": float(ps)}
            for n, u, e, sg, ps in zip(ident.names, ident.units, ident.estimate, ident.sigma, ident.prior_sigma)]
    return {"plant": plant.name, "kinematics": kinematics, "towers": towers,
            "nominal_exit_points_m": plant.exit_points_m, "identified_exit_points_m": plant.exit_points_m + x["exit_offsets_m"],
            "ea_n": plant.cable.ea_n * x["ea_scale"], "linear_mass_kg_per_m": plant.cable.linear_mass_kg_per_m * x["mass_scale"],
            "length_offset_m": x["length_offset_m"], "drum_radius_m": plant.winch.drum_radius_m * x["drum_scale"],
            "tower_stiffness_scale": x["tower_stiffness_scale"], "parameters": rows,
            "weak_combinations": ident.weak, "info": ident.info, "covariance": ident.covariance}


def read_identification(path, plant) -> IdentificationFile:
    """Read ``cdpr identify -o`` output for ``plant``; ValueError says what is wrong (no such file,
    not JSON, another plant, parameters that are not this plant's)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except OSError as err:
        raise ValueError(f"{path}: cannot read the identification ({err.strerror or err})") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err}); expected the output of `cabletrack cdpr identify -o`") from None
    if not isinstance(d, dict) or "parameters" not in d:
        raise ValueError(f"{path}: not an identification (no 'parameters'); expected the output of "
                         "`cabletrack cdpr identify -o`")
    if d.get("plant") != plant.name:
        raise ValueError(f"{path}: an identification of plant {d.get('plant')!r}, not of {plant.name!r}")
    kinematics, towers = d.get("kinematics", "catenary"), d.get("towers", "rigid")
    if kinematics not in ("catenary", "straight") or towers not in ("rigid", "compliant"):
        raise ValueError(f"{path}: kinematics {kinematics!r} / towers {towers!r}: expected catenary or straight, "
                         "rigid or compliant")
    rows = d["parameters"]
    try:
        names, units = [str(q["name"]) for q in rows], [str(q["unit"]) for q in rows]
        x, sig, prior = (np.array([float(q[k]) for q in rows]) for k in ("estimate", "sigma", "prior_sigma"))
        cov = np.asarray(d["covariance"], float) if "covariance" in d else np.diag(sig ** 2)
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: a parameter row without a number ({err!r}); expected name, unit, estimate, "
                         "sigma, prior_sigma per row") from None
    robot, _ = parameter_names(plant, towers=towers)
    if names[:len(robot)] != robot:
        raise ValueError(f"{path}: its parameters ({len(names)}, {names[:2]} ...) are not those of {plant.name}'s "
                         f"cables and {towers} towers ({len(robot)}, {robot[:2]} ...)")
    if cov.shape != (len(names), len(names)) or not (np.all(np.isfinite(x)) and np.all(np.isfinite(cov))):
        raise ValueError(f"{path}: a covariance of shape {cov.shape} or values that are not finite for "
                         f"{len(names)} parameters")
    ident = Identification(names, units, x, cov, sig, prior, np.zeros(0), list(d.get("weak_combinations", [])),
                           dict(d.get("info") or {}))
    return IdentificationFile(ident, kinematics, towers, path)

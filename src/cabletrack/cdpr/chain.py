"""What each element of the chain from drum to receiver does to the cable lengths, at given poses.

For every pose and cable, the change ``dL`` [m] that an element makes to the rope the winch must
pay out (the model with the element minus the model without it); a controller that leaves the
element out commands ``L - dL`` and the true plant (every element in) settles at
``FK(L - dL)``: its position error is the element's ``pose_error_m``. The elements:

- ``stretch``: the elastic shortening of the unstretched length, ``-chord T / (EA + T)``;
- ``sag``: the extra length the catenary needs over a straight elastic cable of its tension;
- ``towers``: the compliant towers (cdpr.supports): catenary IK with the towers deflecting minus
  with them rigid;
- ``lead``: the stretch of the rope from the drum to the pulley (the model measures lengths from
  ``exit_m``), ``-lead (T / (EA + T) - T_home / (EA + T_home))``, with the winch at the tower's
  foot (``lead_lengths_m``, default each exit's height above its tower's foot);
- ``drum``: layering (cdpr.drum): the correction a constant-radius drum (``drum_radius_m``) needs,
  the winches homed at ``T_home`` (the stow pose, as the twin's are);
- ``torsion``: the gearbox and shaft between the drum and its angle measurement twist by
  ``T r^2 / k`` of rope, relative to the homing;
- ``friction``: the pulley's loss changes the lead's tension by ``+-loss T`` (hauling or paying
  out, a hysteresis), so its stretch by ``-+loss T lead / EA``; ``loss`` = 2 % (FEM 1.001 and
  EN 13001-3-2 take a rolling-bearing sheave's efficiency as 0.98; ``pulley_loss``).

Elements whose data the plant lacks (no tower structure, an ideal drum, no torsional stiffness)
are zero. The full model is the catenary IK with compliant towers; the true plant's FK the
catenary FK with compliant towers. Loads: the plant's (weight, hoses), no wind.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .drum import drum_from_plant
from .fk import forward_kinematics
from .ik import inverse_kinematics

ELEMENTS = ("stretch", "sag", "towers", "lead", "drum", "torsion", "friction")
PULLEY_LOSS = 0.02  # a rolling-bearing sheave's efficiency 0.98 (FEM 1.001, EN 13001-3-2)


@dataclass
class ChainEffects:
    """Per pose (n,) and cable (m,): dL[element] (n, m) [m]; pose_error_m[element] (n,) [m] (the
    position error of leaving the element out, NaN where not computed); tensions (n, m) [N] (at the
    attachments) and tension_exit (n, m) [N]; exit_displacement_m (n, m, 3) [m]; lengths_m (n, m)
    [m] of the full model; feasible (n,) bool and reason (n,) str; home_lengths_m (m,) [m]."""

    T_W_R: np.ndarray
    names: tuple
    dL: dict
    pose_error_m: dict
    tensions: np.ndarray
    tension_exit: np.ndarray
    exit_displacement_m: np.ndarray
    lengths_m: np.ndarray
    feasible: np.ndarray
    reason: np.ndarray
    home_lengths_m: np.ndarray
    notes: dict = field(default_factory=dict)


def _lead_lengths(plant) -> np.ndarray:
    towers = {t.name: t for t in plant.towers}
    return np.array([c.exit_m[2] - towers[c.tower].base_m[2] for c in plant.cables], dtype=float)


def chain_effects(plant, T_W_R, *, T_home=None, lead_lengths_m=None, pulley_loss: float = PULLEY_LOSS,
                  pose_errors: bool = True) -> ChainEffects:
    """The effect of each element of the chain (module docstring) at poses T_W_R (n, 4, 4).

    T_home : (4, 4) where the winches were homed (default the stow pose, axis vertical).
    lead_lengths_m : (m,) [m] rope from each drum to its exit_m (default the exit's height above
        its tower's foot: the winch at the foot). pulley_loss : [1] tension lost over a pulley.
    pose_errors : also solve the true plant's FK for every element left out (slower: 5 FK a pose).
    """
    T = np.asarray(T_W_R, dtype=float).reshape(-1, 4, 4)
    if not (0 <= pulley_loss < 1):
        raise ValueError(f"pulley_loss must be in [0, 1), got {pulley_loss}")
    if T_home is None:
        T_home = np.eye(4)
        T_home[:3, 3] = plant.receiver.stow_position_m
    ea = float(plant.cable.ea_n)
    lead = _lead_lengths(plant) if lead_lengths_m is None else np.asarray(lead_lengths_m, float)
    drum = drum_from_plant(plant)
    k_t = plant.winch.torsional_stiffness_n_m_per_rad
    full = inverse_kinematics(plant, T, towers="compliant")
    rigid = inverse_kinematics(plant, T)
    home = inverse_kinematics(plant, np.asarray(T_home, float), towers="compliant")
    L, Lh = full.unstretched_lengths, home.unstretched_lengths
    Te, Th = full.tension_exit, home.tension_exit
    Ta = full.tensions
    dL = {}
    dL["stretch"] = -full.chord_lengths * Ta / (ea + Ta)
    dL["sag"] = full.free_lengths - full.chord_lengths / (1.0 + Ta / ea)
    dL["towers"] = L - rigid.unstretched_lengths
    dL["lead"] = -lead * (Te / (ea + Te) - Th / (ea + Th))
    if drum.layered:
        # a constant radius r0 from the homing: the rope that drum angle really pays out, minus L
        angle = drum.angle_from_length(Lh) + (L - Lh) / drum.radius_m
        dL["drum"] = -(drum.length_from_angle(angle) - L)
    else:
        dL["drum"] = np.zeros_like(L)
    if k_t is not None:
        r, rh = drum.effective_radius(L), drum.effective_radius(Lh)
        dL["torsion"] = -(Te * r * r - Th * rh * rh) / k_t
    else:
        dL["torsion"] = np.zeros_like(L)
    dL["friction"] = pulley_loss * Te * lead / ea  # the hauling sign; paying out flips it
    errors = {k: np.full(len(T), np.nan) for k in ELEMENTS}
    if pose_errors:
        for k in ("towers", "lead", "drum", "torsion", "friction"):
            if not np.any(dL[k]):
                errors[k] = np.zeros(len(T))
                continue
            for i in range(len(T)):
                f, info = forward_kinematics(plant, L[i] - dL[k][i], T[i], towers="compliant")
                errors[k][i] = np.linalg.norm(f.T_W_R[:3, 3] - T[i, :3, 3]) if bool(info.converged) else np.nan
    notes = {"lead_lengths_m": lead, "pulley_loss": pulley_loss, "drum_layered": drum.layered,
             "torsional_stiffness_n_m_per_rad": k_t,
             "compliant_towers": [t.name for t in plant.towers if t.structure is not None]}
    return ChainEffects(T_W_R=T, names=tuple(c.name for c in plant.cables), dL=dL, pose_error_m=errors,
                        tensions=Ta, tension_exit=Te, exit_displacement_m=full.exit_displacement_m,
                        lengths_m=L, feasible=np.asarray(full.feasible) & np.asarray(rigid.feasible),
                        reason=np.asarray(full.reason), home_lengths_m=Lh, notes=notes)

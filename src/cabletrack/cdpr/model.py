"""The cable robot as the controller and the twin see it: one pose at a time, warm-started along a path.

:class:`RobotModel` (a ``typing.Protocol``) is the interface the controller (``cabletrack.control``,
its NOMINAL plant) and the twin (``cabletrack.sim.twin``, the TRUE plant) use:

- ``ik(T_W_R, force_W)`` -> :class:`cabletrack.cdpr.IKResult` of one pose (unstretched lengths,
  tensions, feasibility with its reason);
- ``fk(lengths_m, force_W, T_prior, *, max_iterations)`` -> ``(FKResult, FKInfo)`` of one pose;
- ``wrench_matrix(T_W_R)`` (6, n) and ``compliance(T_W_R, lengths_m)`` (n,) for the tension loop;
- attributes ``plant``, ``n`` (cables), ``tension_margin_n``.

``force_W`` (3,) [N] is the load on the receiver's centre besides the plant's own (the wind); the
weight and the hoses are the plant's (``cdpr.load_wrench``), so every mode shares one load wrench,
one tension distribution (``cdpr.distribute_tensions``) and the swivelling pulleys.

:class:`CableRobotModel` implements it on ``cdpr.inverse_kinematics`` / ``forward_kinematics`` in
one of two cable models (:data:`KINEMATICS` maps the names the command line uses to cdpr's):

- ``"catenary"``: elastic catenary cables (Irvine), the default of the twin and the controller,
  since at mosaic-30m sag changes the unstretched lengths by up to 0.43 m (docs/cdpr.md);
- ``"straight"`` (cdpr's ``"elastic"``): straight elastic cables between the pulley exits and the
  attachments, L0 = (chord + wrap) / (1 + T / EA); no sag, several times faster.

Frames and notation: docs/conventions.md. Wrench matrices have rows (force [N], moment about the
receiver's centre [N m]) in W.

References
----------
[1] A. Pott, "Cable-Driven Parallel Robots: Theory and Application", Springer STAR 120, 2018,
    ch. 3-5 (standard kinematics, force distribution, elasto-geometric forward kinematics).
[2] H. M. Irvine, "Cable Structures", MIT Press, 1981 (the elastic catenary; see catenary.py).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..geometry import cross
from .catenary import tension_derivatives
from .fk import FKInfo, FKResult, forward_kinematics
from .geometry import robot_from_plant
from .ik import TOWERS, IKResult, inverse_kinematics

KINEMATICS = {"catenary": "catenary", "straight": "elastic"}  # model name -> cdpr's cable model

def null_space_turn(N, phi: float) -> np.ndarray | None:
    """The direction (n,) of a tension excitation at the phase phi [rad] of its turn: ``N (cos phi,
    sin phi, 0, ...)`` over a null-space basis N (n, k) (:meth:`CableRobotModel.null_space`), scaled so
    that its largest cable's change is 1; None where there is no null space. The controller's
    ``TensionExcitation`` and the self-calibration's candidate samples turn the tensions by it."""
    N = np.asarray(N, float)
    if N.shape[1] == 0:
        return None
    c = np.zeros(N.shape[1])
    c[0] = np.cos(phi)
    if len(c) > 1:
        c[1] = np.sin(phi)
    v = N @ c
    big = float(np.max(np.abs(v)))
    return None if big < 1e-12 else v / big



@runtime_checkable
class RobotModel(Protocol):
    """What the controller and the twin need of a cable robot model (see the module docstring)."""

    plant: object
    n: int
    tension_margin_n: float

    def ik(self, T_W_R: np.ndarray, force_W: np.ndarray) -> IKResult:
        """Inverse kinematics of one pose (4, 4) under the plant's loads plus force_W (3,) [N]."""

    def fk(self, lengths_m: np.ndarray, force_W: np.ndarray, T_prior: np.ndarray, *,
           max_iterations: int = 30) -> tuple[FKResult, FKInfo]:
        """Equilibrium pose for unstretched lengths (n,) [m] from a nearby prior pose (4, 4)."""

    def wrench_matrix(self, T_W_R: np.ndarray) -> np.ndarray:
        """(6, n) wrench on the receiver of unit tension increases at T_W_R, cable ends fixed."""

    def compliance(self, T_W_R: np.ndarray, lengths_m: np.ndarray) -> np.ndarray:
        """(n,) rope to pay out per unit tension drop at a fixed pose [m/N]."""


class CableRobotModel:
    """:class:`RobotModel` on cdpr (elastic catenary or straight elastic cables, with pulleys).

    plant: the Plant (its exits, pulleys, hoses and rope); kinematics: ``"catenary"`` or
    ``"straight"`` (:data:`KINEMATICS`); ea_n (n,) [N] and linear_mass_kg_per_m (n,) [kg/m]:
    optional per-cable rope properties overriding the plant's one rope type (the twin's true
    cables); tension_margin_n [N]: the IK distributes the tensions within [tension_min + margin,
    tension_max] where it can, else within [tension_min, tension_max] (infeasible only outside
    those), so that the real plant's tensions, which differ from the model's by a few hundred
    newtons (hoses, ropes, exits), stay above tension_min; see ``cabletrack.control.nominal_model``;
    towers: ``"rigid"`` (default) or ``"compliant"`` (the towers with a ``structure`` deflect under
    their cables, in the IK and the FK: cdpr.supports).

    For the tension loop, ``wrench_matrix`` and ``compliance`` are the cables' own (at fixed ends:
    the catenaries' dF/dT, whose tangents turn as the sag changes; the straight cables' chord
    directions and L0 / (EA + T)) at the last IK's pose, else the chords from ``exit_m`` and L0 / EA.

    Speed along a trajectory: each call warm-starts cdpr from the previous call's solution (FK: the
    cables' catenary states; IK: tensions, tangents and catenaries), and the last IK is reused when
    the same pose and load are asked again (the safety check and the rate limit ask for the same pose).
    """

    def __init__(self, plant, *, kinematics: str = "catenary", ea_n=None, linear_mass_kg_per_m=None,
                 tension_margin_n: float = 0.0, towers: str = "rigid"):
        if kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {tuple(KINEMATICS)}, got {kinematics!r}")
        if towers not in TOWERS:
            raise ValueError(f"towers must be one of {TOWERS}, got {towers!r}")
        self.towers = towers
        if not (np.isfinite(tension_margin_n) and tension_margin_n >= 0):
            raise ValueError(f"tension_margin_n must be a finite number >= 0 [N], got {tension_margin_n}")
        if not plant.has_cable_robot:
            raise ValueError(f"plant {plant.name!r} has no cables; a cable robot model needs them")
        self.plant = plant
        self.kinematics = kinematics
        self.cable_model = KINEMATICS[kinematics]
        self.tension_margin_n = float(tension_margin_n)
        self.props = {"ea_n": None if ea_n is None else np.asarray(ea_n, dtype=float),
                      "linear_mass_kg_per_m": None if linear_mass_kg_per_m is None
                      else np.asarray(linear_mass_kg_per_m, dtype=float)}
        self.robot = robot_from_plant(plant, **self.props)
        self.n = self.robot.n_cables
        self.ea = np.broadcast_to(np.asarray(self.robot.ea_n, dtype=float), (self.n,)).copy()
        self._ik_last = None  # (T, force, IKResult, derivatives or None)
        self._fk_last = None  # FKResult of the last converged FK

    # the tension loop's linearisation -------------------------------------------------------
    def _derivatives(self, T):
        """At the last IK's pose T (4, 4), for each cable with both ends fixed: d(force on the receiver)/
        d(tension at the attachment) (n, 3) [1], d(unstretched length)/d(tension) (n,) [m/N] and the
        wrench matrix (6, n) of the former; None when the last IK was elsewhere."""
        last = self._ik_last
        if last is None or not np.array_equal(last[0], T):
            return None
        if last[3] is None:
            r = last[2]
            if self.cable_model == "catenary":
                # from the catenary's closure Jacobian d(dx, dz, T_B)/d(H, V_A, L0), inverted
                c = r.catenary
                w = c.weight_per_length
                d = tension_derivatives(c)  # d(H, V_A, L0)/dT_B
                e_h = np.asarray(r.e_h, float)
                dF = -(d[:, 0:1] * e_h + (d[:, 1] + w * d[:, 2])[:, None] * np.array([0.0, 0.0, 1.0]))
                dL = d[:, 2]
            else:
                # a straight cable's force turns with the pose only; Hooke: L0 (1 + T / EA) = chord + wrap
                u = np.asarray(r.tangent_attachment, float)
                dF = -u
                dL = -np.asarray(r.unstretched_lengths, float) / (self.ea + np.asarray(r.tensions, float))
            rb = np.asarray(r.attachment_points_m, float) - T[:3, 3]
            A = np.vstack([dF.T, cross(rb, dF).T])  # the wrench matrix: asked for twice a step
            A.flags.writeable = False
            self._ik_last = last[:3] + ((dF, dL, A),)
        return self._ik_last[3]

    def _chords(self, T):
        """Attachment arms rb (n, 3) in W [m] and unit chords u (n, 3) from each attachment to exit_m."""
        R, p = T[:3, :3], T[:3, 3]
        rb = self.robot.attachments_m @ R.T
        l = self.robot.exits_m - (p + rb)
        return rb, l / np.linalg.norm(l, axis=1)[:, None]

    def wrench_matrix(self, T_W_R) -> np.ndarray:
        """(6, n) wrench on the receiver of unit tension increases at T_W_R (4, 4) with the lengths
        adjusted so that the cable ends stay put: the cables' dF/dT at the last IK's pose, else the
        chord directions to ``exit_m``."""
        T = np.asarray(T_W_R, dtype=float)
        der = self._derivatives(T)
        if der is None:
            rb, u = self._chords(T)
            return np.vstack([u.T, cross(rb, u).T])
        return der[2]

    def compliance(self, T_W_R, lengths_m) -> np.ndarray:
        """(n,) -dL0/dT at the attachment with both ends fixed [m/N]: the cables' own (sag and
        stretch) when the last IK was at T_W_R (4, 4), else Hooke's L0 / EA."""
        der = self._derivatives(np.asarray(T_W_R, dtype=float))
        return np.asarray(lengths_m, dtype=float) / self.ea if der is None else -der[1]

    # kinematics ----------------------------------------------------------------------------------
    @staticmethod
    def _wrench(force_W):
        return np.concatenate([np.asarray(force_W, dtype=float), np.zeros(3)])

    def ik(self, T_W_R, force_W, *, tension_change_n=None) -> IKResult:
        """cdpr's inverse kinematics of one pose (4, 4) under the plant's loads plus force_W (3,) [N]
        at the receiver's centre; planned above tension_min + margin where it can be.

        tension_change_n (n,) [N]: a change of the internal tensions (the excitation of the robot's
        self-calibration), a vector of the wrench matrix's null space (:meth:`null_space`): the tensions
        are distributed again toward ``t0 + tension_change_n`` (t0 the plain IK's) within the same
        bounds, so they stay within them (the change is clipped where a bound is reached). The pose and
        the load are the same, so the receiver's equilibrium is too; only the cables' stretch, sag and
        the towers' loads change."""
        if tension_change_n is not None and np.any(np.asarray(tension_change_n) != 0):
            return self._ik_changed(T_W_R, force_W, np.asarray(tension_change_n, dtype=float))
        T = np.asarray(T_W_R, dtype=float)
        f = np.asarray(force_W, dtype=float)
        last = self._ik_last
        if last is not None and np.array_equal(last[0], T) and np.array_equal(last[1], f):
            return last[2]
        warm = last[2] if last is not None and bool(last[2].feasible) else None
        kw = dict(external_wrench=self._wrench(f), warm_start=warm, model=self.cable_model, **self.props)
        if self.towers != "rigid":
            kw["towers"] = self.towers
        margin = self.tension_margin_n > 0
        floor = self.plant.cable.tension_min_n + self.tension_margin_n if margin else None
        r = inverse_kinematics(self.plant, T, tension_floor_n=floor, **kw)
        if not bool(r.feasible) and margin:
            # the margin is a preference, the plant's bounds are the limit: where the margin cannot be
            # kept (mosaic-30m's winter afternoons with its first, 12 m lower exits), plan within the bounds
            r = inverse_kinematics(self.plant, T, **kw)
        self._ik_last = (T.copy(), f.copy(), r, None)
        return r

    def null_space(self, T_W_R) -> np.ndarray:
        """(n, k) [1] an orthonormal basis of the wrench matrix's null space at T_W_R (4, 4) (k = 2 for 8
        cables on 6 degrees of freedom): tension changes along it balance themselves and do not move
        the receiver."""
        A = self.wrench_matrix(T_W_R)
        _, s, Vt = np.linalg.svd(A)
        rank = int(np.sum(s > 1e-9 * s.max()))
        return Vt[rank:].T.copy()

    def _ik_changed(self, T_W_R, force_W, change_n):
        T = np.asarray(T_W_R, dtype=float)
        f = np.asarray(force_W, dtype=float)
        last = getattr(self, "_ik_changed_last", None)
        if (last is not None and np.array_equal(last[0], T) and np.array_equal(last[1], f)
                and np.array_equal(last[2], change_n)):
            return last[3]
        r0 = self.ik(T, f)
        if not bool(r0.feasible):
            return r0
        kw = dict(external_wrench=self._wrench(f), warm_start=r0, model=self.cable_model,
                  tension_reference=np.asarray(r0.tensions, float) + change_n, **self.props)
        if self.towers != "rigid":
            kw["towers"] = self.towers
        floor = self.plant.cable.tension_min_n + self.tension_margin_n if self.tension_margin_n > 0 else None
        r = inverse_kinematics(self.plant, T, tension_floor_n=floor, **kw)
        if not bool(r.feasible):
            r = r0  # never worse than without the excitation
        self._ik_changed_last = (T.copy(), f.copy(), change_n.copy(), r)
        return r

    def fk(self, lengths_m, force_W, T_prior, *, max_iterations: int = 30) -> tuple[FKResult, FKInfo]:
        """cdpr's forward kinematics of one pose: (FKResult, FKInfo) for unstretched lengths (n,) [m]
        under the plant's loads plus force_W (3,) [N], from T_prior (4, 4), warm-started from the last
        converged call."""
        res, info = forward_kinematics(self.plant, lengths_m, T_prior, external_wrench=self._wrench(force_W),
                                       model=self.cable_model, max_iterations=max_iterations,
                                       warm_start=self._fk_last, towers=self.towers, **self.props)
        if bool(info.converged):
            self._fk_last = res
        return res, info

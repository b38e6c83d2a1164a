"""The cable robot as the controller and the twin see it: loads, inverse and forward kinematics.

One small interface, :class:`CableRobotModel`, with ``ik`` (pose -> unstretched lengths, tensions) and
``fk`` (unstretched lengths + loads -> equilibrium pose, tensions). The controller uses it on the
NOMINAL plant (its model of the world); the twin uses it on the TRUE plant (the world). Two
implementations: :class:`CatenaryRobotModel` (``cabletrack.cdpr``: elastic catenary cables with
swivelling pulleys; the default of the twin and the controller, since at mosaic-30m sag changes the
unstretched lengths by up to 0.43 m, docs/cdpr.md) and :class:`CableRobotModel` (straight elastic
cables, each a linear spring of stiffness EA / L0 between its exit point and its attachment; no sag,
about ten times faster: the ``straight`` option).

Frames and notation: docs/conventions.md. Wrenches are (force (3) [N], moment about the receiver's centre
(3) [N m]) in W.

References
----------
[1] S. Kawamura, H. Kino, C. Won, "High-speed manipulation by using parallel wire-driven robots",
    Robotica 18(1), 2000 (wrench matrix of a cable robot, straight cables).
[2] A. Pott, "Cable-Driven Parallel Robots: Theory and Application", Springer STAR 120, 2018,
    ch. 3-5 (standard kinematics, force distribution, elasto-geometric forward kinematics).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from cabletrack.cdpr.statics import air_density, wind_force
from cabletrack.geometry import T_from_Rt, cross, skew

log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class Loads:
    """External loads on the receiver other than the cables.

    mass_kg: receiver mass [kg]; center_of_mass_R: (3,) in R [m]; hose_points_R: (h, 3) in R [m];
    hose_forces_W: (h, 3) in W [N]; force_W: (3,) extra force at the receiver's centre (wind) [N].
    """

    mass_kg: float
    center_of_mass_R: np.ndarray
    hose_points_R: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    hose_forces_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    force_W: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_plant(cls, plant, force_W=None) -> "Loads":
        r = plant.receiver
        pts = np.array([h.attachment_m for h in r.hoses], dtype=float).reshape(-1, 3)
        fs = np.array([h.force_n for h in r.hoses], dtype=float).reshape(-1, 3)
        return cls(float(r.mass_kg), np.asarray(r.center_of_mass_m, dtype=float), pts, fs,
                   np.zeros(3) if force_W is None else np.asarray(force_W, dtype=float))

    def with_force(self, force_W) -> "Loads":
        return Loads(self.mass_kg, self.center_of_mass_R, self.hose_points_R, self.hose_forces_W,
                     np.asarray(force_W, dtype=float))

    def wrench(self, T_W_R) -> np.ndarray:
        """(6,) external wrench (force [N], moment about the receiver centre [N m]) in W at pose T_W_R."""
        R = T_W_R[:3, :3]
        g = np.array([0.0, 0.0, -self.mass_kg * GRAVITY_M_S2])
        f = g + self.hose_forces_W.sum(axis=0) + self.force_W
        m = cross(R @ self.center_of_mass_R, g)
        if len(self.hose_points_R):
            m = m + cross(self.hose_points_R @ R.T, self.hose_forces_W).sum(axis=0)
        return np.concatenate([f, m])


def wind_drag(plant, T_W_R, wind_W) -> np.ndarray:
    """Drag (..., 3) [N] on the receiver at poses T_W_R (..., 4, 4) for wind velocities (..., 3) [m/s]
    in W: ``cabletrack.cdpr.wind_force`` on the poses' axes (cross-flow principle)."""
    return wind_force(plant, np.asarray(T_W_R)[..., :3, 2], wind_W)


@dataclass(frozen=True)
class IKResult:
    """lengths_m: (n,) unstretched cable lengths [m]; tensions_n: (n,) [N]; chord_m: (n,) [m];
    feasible: tensions within bounds and lengths within range; reason: '' when feasible."""

    lengths_m: np.ndarray
    tensions_n: np.ndarray
    chord_m: np.ndarray
    feasible: bool
    reason: str


@dataclass(frozen=True)
class FKResult:
    """T_W_R: (4, 4) equilibrium pose; tensions_n: (n,) [N]; converged; iterations; residual_n: the
    norm of the force/moment imbalance [N, N m]; reason: '' when converged."""

    T_W_R: np.ndarray
    tensions_n: np.ndarray
    converged: bool
    iterations: int
    residual_n: float
    reason: str


class CableRobotModel:
    """Straight elastic cables between fixed exit points and receiver attachments ([2] ch. 3, 5).

    plant: a cabletrack Plant with cables; ``exit_points_m`` and per-cable ``ea_n`` may be overridden
    (the twin's true plant): exit_points_m (n, 3) [m], ea_n (n,) [N], tension_ref_n: tension the
    distribution aims for [N] (default: geometric mean of the bounds, a compromise between stiffness
    and margin); tension_margin_n [N]: the distribution stays at least this far above tension_min
    where it can (a nominal model's margin for the true plant's errors; see
    :func:`nominal_straight_model`), else within the plant's own bounds.
    """

    def __init__(self, plant, *, exit_points_m=None, ea_n=None, tension_ref_n=None, tension_margin_n: float = 0.0):
        if not plant.has_cable_robot:
            raise ValueError(f"plant {plant.name!r} has no cables; a cable robot model needs them")
        self.plant = plant
        self.exits = np.asarray(plant.exit_points_m if exit_points_m is None else exit_points_m, dtype=float)
        self.attach = plant.attachment_points_m
        n = len(self.attach)
        if self.exits.shape != (n, 3):
            raise ValueError(f"exit_points_m must have shape ({n}, 3), got {self.exits.shape}")
        self.ea = np.full(n, plant.cable.ea_n) if ea_n is None else np.asarray(ea_n, dtype=float)
        self.t_min = plant.cable.tension_min_n
        self.t_max = plant.cable.tension_max_n
        self.t_ref = float(np.sqrt(self.t_min * self.t_max)) if tension_ref_n is None else float(tension_ref_n)
        if not (np.isfinite(tension_margin_n) and 0 <= tension_margin_n < self.t_max - self.t_min):
            raise ValueError(f"tension_margin_n must be >= 0 and below tension_max - tension_min "
                             f"({self.t_max - self.t_min:.0f} N), got {tension_margin_n}")
        self.tension_margin_n = float(tension_margin_n)
        self.length_range = (plant.cable.length_min_m, plant.cable.length_max_m)
        self.n = n

    # geometry ---------------------------------------------------------------------------------
    def geometry(self, T_W_R):
        """Chord vectors: (rb (n,3) attachment offsets in W [m], u (n,3) unit toward the exits, d (n,) [m])."""
        R, p = T_W_R[:3, :3], T_W_R[:3, 3]
        rb = self.attach @ R.T
        l = self.exits - (p + rb)
        d = np.linalg.norm(l, axis=1)
        return rb, l / d[:, None], d

    def wrench_matrix(self, T_W_R) -> np.ndarray:
        """(6, n) structure matrix: column i is the wrench of unit tension in cable i ([1] Eq. 2)."""
        rb, u, _ = self.geometry(T_W_R)
        return np.vstack([u.T, cross(rb, u).T])

    # inverse kinematics -----------------------------------------------------------------------
    def tensions(self, T_W_R, loads: Loads):
        """Tensions (n,) [N] balancing the loads, closest to the reference tension; and a reason ('' if ok).

        Minimum-norm deviation from t_ref (the closed-form fast path, [2] sec. 4.3); when that leaves the
        bounds [tension_min + margin, tension_max], a bounded least-squares with the balance as a heavily
        weighted constraint; where the margin cannot be kept, the same within [tension_min, tension_max].
        """
        A = self.wrench_matrix(T_W_R)
        w = loads.wrench(T_W_R)
        t0 = np.full(self.n, self.t_ref)
        t = t0 + np.linalg.lstsq(A, -w - A @ t0, rcond=None)[0]
        floor = self.t_min + self.tension_margin_n
        if np.all(t >= floor - 1e-6) and np.all(t <= self.t_max + 1e-6):
            return t, ""
        from scipy.optimize import lsq_linear

        k = 1e3
        for lower in dict.fromkeys((floor, self.t_min)):  # the margin is a preference, the bounds the limit
            sol = lsq_linear(np.vstack([k * A, np.eye(self.n) / self.t_ref]),
                             np.concatenate([-k * w, t0 / self.t_ref]), bounds=(lower, self.t_max))
            t = sol.x
            res = np.linalg.norm(A @ t + w)
            if res <= 1.0:
                break
        if res > 1.0:
            lo = [i for i in range(self.n) if t[i] <= self.t_min * 1.001]
            hi = [i for i in range(self.n) if t[i] >= self.t_max * 0.999]
            names = [c.name for c in self.plant.cables]
            return t, (f"no tensions within [{self.t_min:.0f}, {self.t_max:.0f}] N balance the loads "
                       f"(residual {res:.0f}); at lower bound {[names[i] for i in lo]}, upper {[names[i] for i in hi]}")
        return t, ""

    def ik(self, T_W_R, loads: Loads) -> IKResult:
        """Unstretched lengths [m] and tensions [N] that hold the receiver at T_W_R under the loads."""
        _, _, d = self.geometry(T_W_R)
        t, reason = self.tensions(T_W_R, loads)
        L0 = d / (1.0 + t / self.ea)  # Hooke: d = L0 (1 + t / EA)
        lo, hi = self.length_range
        if not reason and (np.any(L0 < lo) or np.any(L0 > hi)):
            reason = f"cable lengths {L0.min():.2f}..{L0.max():.2f} m outside [{lo}, {hi}] m"
        return IKResult(L0, t, d, reason == "", reason)

    def compliance(self, T_W_R, lengths_m) -> np.ndarray:
        """(n,) rope to pay out per unit tension drop at a fixed pose [m/N]: -dL0/dT = L0 / EA (Hooke)."""
        return np.asarray(lengths_m, dtype=float) / self.ea

    # forward kinematics -----------------------------------------------------------------------
    def _residual(self, T, L0, loads):
        rb, u, d = self.geometry(T)
        t = self.ea * (d - L0) / L0
        t = np.where(t > 0, t, 0.0)  # a slack cable pushes nothing
        A = np.vstack([u.T, cross(rb, u).T])
        return A @ t + loads.wrench(T), t

    def stiffness(self, T_W_R, L0, loads: Loads) -> np.ndarray:
        """(6, 6) stiffness K = -d(imbalance)/dx at a pose, analytic, over a left perturbation
        x = (rotation vector, translation) of the pose; rows (force [N], moment [N m]).

        Per taut cable K_i = (EA/L0) u u^T + (t/d)(I - u u^T) (elastic plus geometric stiffness,
        [2] sec. 5.5); the moment rows add the load-dependent terms of the cable forces, the weight and
        the hoses turning with the receiver.
        """
        R = T_W_R[:3, :3]
        rb, u, d = self.geometry(T_W_R)
        t = self.ea * (d - L0) / L0
        taut = t > 0
        t = np.where(taut, t, 0.0)
        uu = u[:, :, None] * u[:, None, :]
        Ki = (np.where(taut, self.ea / L0, 0.0)[:, None, None] * uu
              + (t / d)[:, None, None] * (np.eye(3) - uu))
        S = skew(rb)
        F = skew(t[:, None] * u)
        J = np.zeros((6, 6))
        J[:3, 3:] = -Ki.sum(axis=0)
        J[:3, :3] = (Ki @ S).sum(axis=0)
        J[3:, 3:] = -(S @ Ki).sum(axis=0)
        J[3:, :3] = (F @ S + S @ Ki @ S).sum(axis=0)
        g = np.array([0.0, 0.0, -loads.mass_kg * GRAVITY_M_S2])
        J[3:, :3] += skew(g) @ skew(R @ loads.center_of_mass_R)
        for h, fh in zip(loads.hose_points_R, loads.hose_forces_W):
            J[3:, :3] += skew(fh) @ skew(R @ h)
        return -J

    def fk(self, lengths_m, loads: Loads, T_prior, *, tol_n: float = 1e-6, max_iterations: int = 30) -> FKResult:
        """Equilibrium pose for unstretched lengths (n,) [m] from a nearby prior pose (Newton's method
        with the analytic stiffness, [2] sec. 5.4). Converged when the imbalance is below ``tol_n``
        times the receiver's weight [N]; not converged (with the reason) otherwise.
        """
        L0 = np.asarray(lengths_m, dtype=float)
        T = np.array(T_prior, dtype=float)
        scale = max(loads.mass_kg * GRAVITY_M_S2, 1.0)
        r, t = self._residual(T, L0, loads)
        norm = float(np.linalg.norm(r))
        for it in range(max_iterations + 1):
            if norm < tol_n * scale:
                return FKResult(T, t, True, it, norm, "")
            if it == max_iterations:
                break
            try:
                dx = np.linalg.solve(self.stiffness(T, L0, loads), r)
            except np.linalg.LinAlgError:
                return FKResult(T, t, False, it, norm, "singular stiffness")
            step = np.linalg.norm(dx[3:]) + np.linalg.norm(dx[:3])
            if step > 0.5:  # damp large steps far from equilibrium
                dx *= 0.5 / step
            for _ in range(8):  # backtracking: accept a step only if the imbalance falls
                T_new = _perturb(T, dx)
                r_new, t_new = self._residual(T_new, L0, loads)
                norm_new = float(np.linalg.norm(r_new))
                if norm_new < norm:
                    break
                dx *= 0.5
            T, r, t, norm = T_new, r_new, t_new, norm_new
        return FKResult(T, t, False, max_iterations, norm, "not converged")


def _rodrigues(r):
    """Rotation matrix (3, 3) of one rotation vector (3,) [rad] (Rodrigues' formula, no scipy overhead)."""
    th = float(np.sqrt(r @ r))
    K = skew(r)
    if th < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (np.sin(th) / th) * K + ((1.0 - np.cos(th)) / th**2) * (K @ K)


def _perturb(T, dx):
    """exp(dx) applied on the left in W: R' = exp([dr]x) R, t' = t + dt (docs/conventions.md)."""
    out = np.array(T, dtype=float)
    out[:3, :3] = _rodrigues(np.asarray(dx[:3], dtype=float)) @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + dx[3:]
    return out


def cdpr_backend():
    """The cdpr package's module when it offers what this interface needs, else None (logged)."""
    try:
        import cabletrack.cdpr as cdpr
    except ImportError:  # pragma: no cover
        return None
    needed = ("inverse_kinematics", "forward_kinematics")
    if all(hasattr(cdpr, n) for n in needed):
        return cdpr
    log.info("cabletrack.cdpr lacks %s; using the straight elastic cable model", needed)
    return None


def pose_from_center_axis(center_m, axis, spin_from=None) -> np.ndarray:
    """(4, 4) pose with its origin at center (3,) [m] and +z_R along axis (3,) (smallest rotation from
    +z_W, or from ``spin_from``'s z axis when given, so that the spin follows that pose)."""
    from cabletrack.geometry import rotation_between

    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    if spin_from is None:
        R = rotation_between(np.array([0.0, 0.0, 1.0]), a)
    else:
        R = rotation_between(spin_from[:3, 2], a) @ spin_from[:3, :3]
    return T_from_Rt(R, np.asarray(center_m, dtype=float))


class CatenaryRobotModel:
    """The same interface as :class:`CableRobotModel` on ``cabletrack.cdpr`` (elastic catenary cables,
    swivelling pulleys): the model with sag, which the controller's nominal model and the twin's true
    plant use by default (sag changes the unstretched lengths by up to 0.43 m at mosaic-30m,
    docs/cdpr.md).

    plant: the Plant (its exits, hoses and rope); ea_n (n,) [N] and linear_mass_kg_per_m (n,) [kg/m]:
    optional per-cable rope properties overriding the plant's one rope type (the twin's true cables);
    tension_margin_n [N]: the IK distributes the tensions within [tension_min + margin, tension_max]
    where it can, else within [tension_min, tension_max] (infeasible only outside those), so that
    the real plant's tensions, which differ from the model's by a few hundred newtons (hoses, ropes, exits), stay above tension_min; see
    :func:`nominal_catenary_model`.
    The plant's own loads (weight, hoses) come from the plant (cdpr's ``load_wrench``); of a
    :class:`Loads` only ``force_W`` (the wind) is passed on, as an external wrench at the centre.
    For the tension loop, ``wrench_matrix`` and ``compliance`` are the catenaries' (at fixed ends) at
    the last IK's pose, else the straight model's.

    Speed along a trajectory: each call warm-starts cdpr from the previous call's solution (FK: the
    cables' catenary states; IK: tensions, tangents and catenaries), and the last IK is reused when
    the same pose and load are asked again (the safety check and the rate limit ask for the same pose).
    """

    def __init__(self, plant, *, ea_n=None, linear_mass_kg_per_m=None, tension_margin_n: float = 0.0):
        from cabletrack import cdpr

        if not (np.isfinite(tension_margin_n) and tension_margin_n >= 0):
            raise ValueError(f"tension_margin_n must be a finite number >= 0 [N], got {tension_margin_n}")
        self.cdpr = cdpr
        self.plant = plant
        self.tension_margin_n = float(tension_margin_n)
        self.straight = CableRobotModel(plant, ea_n=ea_n)
        self.ea = self.straight.ea
        self.n = self.straight.n
        self.t_min, self.t_max = self.straight.t_min, self.straight.t_max
        self.props = {"ea_n": None if ea_n is None else np.asarray(ea_n, dtype=float),
                      "linear_mass_kg_per_m": None if linear_mass_kg_per_m is None
                      else np.asarray(linear_mass_kg_per_m, dtype=float)}
        self._ik_last = None  # (T, force, cdpr IKResult, IKResult, derivatives or None)
        self._fk_last = None  # cdpr FKResult

    def _derivatives(self, T):
        """At the last IK's pose T (4, 4), for each cable with both ends fixed: d(force on the receiver)/
        d(tension at the attachment) (n, 3) [1] and d(unstretched length)/d(tension) (n,) [m/N], from the
        catenary's closure Jacobian; None when the last IK was elsewhere."""
        last = self._ik_last
        if last is None or not np.array_equal(last[0], T):
            return None
        if last[4] is None:
            r = last[2]
            c = r.catenary
            H, VA, L0, w = c.horizontal_force, c.vertical_force_a, c.unstretched_length, c.weight_per_length
            _, _, J = self.cdpr.catenary_spans(H, VA, L0, c.ea, w, jacobian=True)
            VB = VA + w * L0
            TB = np.hypot(H, VB)
            M = np.zeros(H.shape + (3, 3))  # d(dx, dz, T_B)/d(H, V_A, L0)
            M[..., :2, :] = J
            M[..., 2, 0], M[..., 2, 1], M[..., 2, 2] = H / TB, VB / TB, w * VB / TB
            e3 = np.zeros(H.shape + (3, 1))
            e3[..., 2, 0] = 1.0
            d = np.linalg.solve(M, e3)[..., 0]  # d(H, V_A, L0)/dT_B
            e_h = np.asarray(r.e_h, float)
            dF = -(d[:, 0:1] * e_h + (d[:, 1] + w * d[:, 2])[:, None] * np.array([0.0, 0.0, 1.0]))
            self._ik_last = last[:4] + ((dF, d[:, 2]),)
        return self._ik_last[4]

    def wrench_matrix(self, T_W_R):
        """(6, n) wrench on the receiver of unit tension increases at T_W_R (4, 4) with the lengths
        adjusted so that the cable ends stay put: the catenaries' dF/dT (their tangents turn as the sag
        changes) when the last IK was at this pose, else the chord directions (the straight model's)."""
        T = np.asarray(T_W_R, dtype=float)
        der = self._derivatives(T)
        if der is None:
            return self.straight.wrench_matrix(T)
        rb = np.asarray(self._ik_last[2].attachment_points_m, float) - T[:3, 3]
        return np.vstack([der[0].T, cross(rb, der[0]).T])

    def compliance(self, T_W_R, lengths_m) -> np.ndarray:
        """(n,) -dL0/dT at the attachment with both ends fixed [m/N]: the catenary's (sag and stretch)
        when the last IK was at T_W_R (4, 4), else Hooke's L0 / EA."""
        der = self._derivatives(np.asarray(T_W_R, dtype=float))
        return self.straight.compliance(T_W_R, lengths_m) if der is None else -der[1]

    def _wrench(self, loads):
        return np.concatenate([np.asarray(loads.force_W, dtype=float), np.zeros(3)])

    def ik(self, T_W_R, loads: Loads) -> IKResult:
        T = np.asarray(T_W_R, dtype=float)
        f = np.asarray(loads.force_W, dtype=float)
        last = self._ik_last
        if last is not None and np.array_equal(last[0], T) and np.array_equal(last[1], f):
            return last[3]
        warm = last[2] if last is not None and bool(last[2].feasible) else None
        kw = dict(external_wrench=self._wrench(loads), warm_start=warm, **self.props)
        margin = self.tension_margin_n > 0
        floor = self.plant.cable.tension_min_n + self.tension_margin_n if margin else None
        r = self.cdpr.inverse_kinematics(self.plant, T, tension_floor_n=floor, **kw)
        if not bool(r.feasible) and margin:
            # the margin is a preference, the plant's bounds are the limit: where the margin cannot be
            # kept (mosaic-30m's winter afternoons with its first, 12 m lower exits), plan within the bounds
            r = self.cdpr.inverse_kinematics(self.plant, T, **kw)
        out = IKResult(np.asarray(r.unstretched_lengths, float), np.asarray(r.tensions, float),
                       np.asarray(r.chord_lengths, float), bool(r.feasible), str(r.reason) if not r.feasible else "")
        self._ik_last = (T.copy(), f.copy(), r, out, None)
        return out

    def fk(self, lengths_m, loads: Loads, T_prior, *, tol_n: float = 1e-6, max_iterations: int = 30) -> FKResult:
        r = self.cdpr.forward_kinematics(self.plant, lengths_m, T_prior, external_wrench=self._wrench(loads),
                                         max_iterations=max_iterations, warm_start=self._fk_last, **self.props)
        if bool(r.converged):
            self._fk_last = r
        return FKResult(np.asarray(r.T_W_R, float), np.asarray(r.tensions, float), bool(r.converged),
                        int(r.iterations), float(r.residual_force_n), str(r.reason))


def nominal_straight_model(plant) -> CableRobotModel:
    """The controller's straight-cable model of a plant, with the same margin as
    :func:`nominal_catenary_model` (tension_min above tension_min): without it the distribution holds
    slack-side cables at exactly tension_min and the true plant's, with its errors, a few N below
    (mosaic-30m near the stow pose, lower exits at 10 m)."""
    return CableRobotModel(plant, tension_margin_n=plant.cable.tension_min_n)


def nominal_catenary_model(plant) -> CatenaryRobotModel:
    """The controller's nominal model of a plant: the elastic catenary with the plant file's rope, its
    tensions planned at least ``tension_min`` above ``tension_min`` (margin = tension_min: at
    mosaic-30m, 500 N). Measured on the twin at mosaic-30m with the default errors: without the margin
    the cdpr distribution holds the low-sun poses' slack-side cables at exactly tension_min and the
    true ones sit 100 to 260 N below it. Where the margin cannot be kept (with the first layout's 12 m lower
    exits, about 10 minutes of the December 21 afternoon) the plan falls back to the plant's
    own bounds rather than declaring the pose unsafe."""
    return CatenaryRobotModel(plant, tension_margin_n=plant.cable.tension_min_n)


def nominal_model(plant, kinematics: str = "catenary"):
    """The controller's nominal model for a cable model name: 'catenary' (:func:`nominal_catenary_model`)
    or 'straight' (:func:`nominal_straight_model`)."""
    if kinematics == "catenary":
        return nominal_catenary_model(plant)
    if kinematics == "straight":
        return nominal_straight_model(plant)
    raise ValueError(f"kinematics must be 'catenary' or 'straight', got {kinematics!r}")

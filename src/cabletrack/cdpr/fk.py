"""Forward kinematics (elasto-geometric): unstretched lengths + loads -> equilibrium pose, tensions.

Given the rope each winch has paid out (unstretched, measured from ``exit_m``, pulley wrap
included) and the load, the receiver settles where the cable forces balance it. Each cable's
force follows from its elastic catenary between the pulley exit and the attachment point
(catenary.elastic_catenary, warm-started); the pose is found by Newton's method on the 6
equilibrium equations from a nearby prior pose, with the analytic Jacobian of the wrench
(the stiffness matrix, stiffness.py, with the sign reversed) and a backtracking line search.
The swivelling pulleys' exit points are updated from the catenary tangents at every step
(their small effect on the Jacobian is left out, which costs a little convergence speed only);
for straight elastic cables the exit, the wrap and the tension are closed forms of the pose and
the Jacobian has the pulley terms, so Newton converges as with fixed exits.

Pose increments are left perturbations in W (docs/conventions.md): R = exp([dr]x) R, t = t + dt.

References: see ik.py; the elasto-geometric model: A. Pott, "Cable-Driven Parallel Robots",
Springer Tracts in Advanced Robotics 120, 2018, ch. 5 (forward kinematics with elastic cables).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import R_from_rvec, cross, skew
from . import _kernels as _k
from .catenary import CatenaryResult, elastic_catenary
from .geometry import (EZ, CableRobot, attachment_points_world, chord_tangent, horizontal_frame, pulley_exit,
                       kernel_arrays, robot_from_plant, spans, straight_tangent)
from .statics import load_wrench, wind_force

FK_MODELS = ("catenary", "elastic")


@dataclass
class CableState:
    """Cables at a pose for given unstretched lengths: forces on the receiver and their Jacobian."""

    forces: np.ndarray  # (n, m, 3) [N]
    K: np.ndarray  # (n, m, 3, 3) dF/dB [N/m]
    tangent: np.ndarray  # (n, m, 2) tangent at the exit
    tension_exit: np.ndarray  # (n, m) [N]
    tension_attachment: np.ndarray  # (n, m) [N]
    slack: np.ndarray  # (n, m) bool
    catenary: CatenaryResult | None
    exit_points: np.ndarray  # (n, m, 3)
    e_h: np.ndarray
    free_lengths: np.ndarray
    predictor: tuple | None = None  # (D, Dz, d(H, V_A)/d(D, Dz)) for the next warm start
    warm: tuple | None = None  # (H, V_A) + predictor: the next call's init (catenary only)
    columns: np.ndarray | None = None  # (n, m, 15) the compiled kernel's per-cable state (catenary only)


def cable_state(robot: CableRobot, B, lengths, tangent, tension_exit, *, model="catenary", init=None) -> CableState:
    """Forces (n, m, 3) and dF/dB of cables with unstretched ``lengths`` (n, m) ending at B (n, m, 3)."""
    dx, dz, p, beta, e_h = spans(robot, B, tangent)
    D, _ = horizontal_frame(robot, B)
    Ds = np.maximum(D, 1e-9)
    ea = robot.ea_n
    free = lengths - robot.pulley_radius_m * beta / (1.0 + tension_exit / ea)
    free = np.maximum(free, 1e-3)
    if model == "catenary":
        wl = robot.weight_per_length_n_m
        if init is None:  # cold start: the plain catenary, then the pulley-coupled Newton below
            cat0 = elastic_catenary(dx, dz, free, ea, wl)
            init = (cat0.horizontal_force, cat0.vertical_force_a)
            slack0, it0 = cat0.slack, cat0.iterations
        else:
            slack0, it0 = np.zeros(D.shape, bool), np.zeros(D.shape, int)
        # the closures with the pulley coupled in: the exit point and the wrapped length follow the
        # tangent (H, V_A) / T_A; Newton with the total Jacobian (which also gives the exact dF/dB),
        # backtracking, all cables together (compiled: _kernels.catenary_cable_forces)
        shp = D.shape
        Bf = np.ascontiguousarray(np.broadcast_to(B, shp + (3,)), dtype=float).reshape(-1, shp[-1], 3)
        Lf = np.ascontiguousarray(np.broadcast_to(lengths, shp), dtype=float).reshape(Bf.shape[:2])
        F, K, c, e_h = _k.catenary_cable_forces(Bf, Lf, *_warm_arrays(init, shp), *kernel_arrays(robot))
        sh = lambda x: x.reshape(shp + x.shape[2:])  # noqa: E731
        return _catenary_state(robot, sh(F), sh(K), sh(c), sh(e_h), slack0, it0)
    # straight elastic cable from its swivelling pulley, in closed form: the tangent from B to the
    # pulley (geometry.straight_tangent), wrap beta; Hooke on the whole rope, L (1 + T/EA) = l + r beta.
    r = robot.pulley_radius_m
    u2 = straight_tangent(robot, B)
    p, beta = pulley_exit(robot, e_h, u2)
    v = B - p
    ell = np.linalg.norm(v, axis=-1)
    U = u2[..., 0:1] * e_h + u2[..., 1:2] * EZ  # unit, from the exit point toward B
    T = ea * ((ell + r * beta) / lengths - 1.0)
    slack = T <= 0
    T = np.maximum(T, 0.0)
    free = np.maximum(lengths - r * beta / (1.0 + T / ea), 1e-3)
    # dF/dB with the pulley: d(l + r beta)/dB = U; U turns in the cable's plane about the tangent
    # point (arm l) and with the plane about the swivel axis (arm D, scaled by its horizontal part)
    N = -u2[..., 1:2] * e_h + u2[..., 0:1] * EZ
    e_p = np.stack([-e_h[..., 1], e_h[..., 0], np.zeros_like(D)], axis=-1)
    outer = lambda a: a[..., :, None] * a[..., None, :]  # noqa: E731
    K = (-((ea / lengths) * ~slack)[..., None, None] * outer(U)
         - (T / ell)[..., None, None] * outer(N) - (T * u2[..., 0] / Ds)[..., None, None] * outer(e_p))
    return CableState(-T[..., None] * U, K, u2, T, T, slack, None, p, e_h, free)


def _warm_arrays(init, shape):
    """The kernels' warm start (H, V_A, predict, D, Dz, G), each (n, m, ...), of cables of shape (..., m)
    from init (H, V_A[, D, Dz, G])."""
    nm = (int(np.prod(shape[:-1], dtype=int)), shape[-1])

    def flat(x, extra=()):
        x = np.asarray(x, float)
        if x.shape != nm + extra:
            x = np.broadcast_to(x, shape + extra).reshape(nm + extra)
        return np.ascontiguousarray(x)

    if len(init) == 5:
        return flat(init[0]), flat(init[1]), True, flat(init[2]), flat(init[3]), flat(init[4], (2, 2))
    z = np.zeros(nm)
    return flat(init[0]), flat(init[1]), False, z, z, np.zeros(nm + (2, 2))


def _catenary_state(robot, F, K, c, e_h, slack0, it0, with_catenary: bool = True) -> CableState:
    """A CableState from _kernels.catenary_cable_forces' arrays (per-cable columns c (..., 15));
    without the CatenaryResult (catenary None) where only the forces and the warm start are needed."""
    H, VA, VB, TA, TB, free, res, D, Dz = (c[..., i] for i in range(9))
    G = c[..., 9:13].reshape(c.shape[:-1] + (2, 2))
    tan = c[..., 13:15]
    ok = res < 1e-9
    slack = slack0 | ~(H > 0)
    cat = p = None
    if with_catenary:
        r = robot.pulley_radius_m
        p, _ = pulley_exit(robot, e_h, tan)
        cat = CatenaryResult(dx=D - r * (1 - tan[..., 1]), dz=Dz - r * tan[..., 0], unstretched_length=free,
                             ea=np.broadcast_to(robot.ea_n, H.shape),
                             weight_per_length=np.broadcast_to(robot.weight_per_length_n_m, H.shape),
                             horizontal_force=H, vertical_force_a=VA, vertical_force_b=VB, tension_a=TA,
                             tension_b=TB, converged=ok, slack=slack, iterations=it0, residual_m=res,
                             reason=np.where(ok, "", "catenary closure not met"))
    return CableState(F, K, tan, TA, TB, slack | ~ok, cat, p, e_h, free, predictor=(D, Dz, G), warm=(H, VA, D, Dz, G),
                      columns=c)


def wrench_jacobian(state: CableState, b, load_forces=(), load_arms=()):
    """d(total wrench)/d(pose) (n, 6, 6): rows (force, moment), columns (dr, dt), left perturbation.

    b (n, m, 3) attachment arms; load_forces/arms: constant forces at arms (n, 3) that rotate with R.
    """
    K = state.K
    F = state.forces
    Sb = skew(b)  # (n, m, 3, 3)
    SF = skew(F)
    J = np.zeros(b.shape[:-2] + (6, 6))
    J[..., :3, :3] = -np.sum(K @ Sb, axis=-3)
    J[..., :3, 3:] = np.sum(K, axis=-3)
    J[..., 3:, :3] = np.sum(SF @ Sb - Sb @ K @ Sb, axis=-3)
    J[..., 3:, 3:] = np.sum(Sb @ K, axis=-3)
    for f, c in zip(load_forces, load_arms):
        J[..., 3:, :3] += skew(f) @ skew(c)
    return J


_POINT_LOADS: dict = {}  # id(receiver) -> (receiver, loads); plants are frozen


def _point_loads(plant):
    """The receiver's constant point loads (weight, hoses): forces (k, 3) [N] in W and their arms
    (k, 3) [m] in R (as statics.load_wrench has them); read-only, built once per receiver."""
    rec = plant.receiver
    hit = _POINT_LOADS.get(id(rec))
    if hit is not None and hit[0] is rec:
        return hit[1]
    from .catenary import G0

    forces = [[0.0, 0.0, -rec.mass_kg * G0]] + [h.force_n for h in rec.hoses]
    arms = [rec.center_of_mass_m] + [h.attachment_m for h in rec.hoses]
    out = (np.array(forces, dtype=float).reshape(-1, 3), np.array(arms, dtype=float).reshape(-1, 3))
    for a in out:
        a.flags.writeable = False
    if len(_POINT_LOADS) >= 32:
        _POINT_LOADS.pop(next(iter(_POINT_LOADS)))
    _POINT_LOADS[id(rec)] = (rec, out)
    return out


def _load_terms(plant, R):
    """Constant load forces and their arms (rotating with the receiver), for the Jacobian."""
    f, a = _point_loads(plant)
    return [np.broadcast_to(fk, R.shape[:-1]) for fk in f], [R @ ak for ak in a]


@dataclass
class FKResult:
    """Equilibrium poses (...,): the result of forward_kinematics (its FKInfo says how it was found).

    T_W_R (..., 4, 4); tensions (..., m) [N] at the attachments; tension_exit (..., m) [N];
    slack (..., m) bool; jacobian (..., 6, 6): d(wrench)/d(pose) at the solution (minus the
    stiffness matrix). cable_init, tangent: the cables' solved states, for ``warm_start`` of the
    next call.
    """

    T_W_R: np.ndarray
    tensions: np.ndarray
    tension_exit: np.ndarray
    slack: np.ndarray
    jacobian: np.ndarray
    cable_init: tuple | None = None
    tangent: np.ndarray | None = None
    exit_displacement_m: np.ndarray | None = None


@dataclass
class FKInfo:
    """How forward_kinematics stopped, per pose (...,): converged bool (a stable equilibrium with
    every cable taut); balanced bool (a stable equilibrium, slack cables or not: the receiver hangs on
    the taut ones, as a real plant does until its tensions are regulated); iterations (Newton steps);
    residual_force_n [N] and residual_moment_nm [N m]: the imbalance left; reason str, empty when
    converged (else why it stopped: not converged, a slack cable, an unstable equilibrium, no
    equilibrium near the prior)."""

    converged: np.ndarray
    balanced: np.ndarray
    iterations: np.ndarray
    residual_force_n: np.ndarray
    residual_moment_nm: np.ndarray
    reason: np.ndarray


def forward_kinematics(plant, unstretched_lengths, prior_T_W_R=None, *, external_wrench=None, wind_velocity=None,
                       model: str = "catenary", tol_n: float = 1e-7, max_iterations: int = 40,
                       warm_start: "FKResult | None" = None, fallback: bool = True, ea_n=None,
                       linear_mass_kg_per_m=None, towers: str = "rigid", exit_offsets_m=None,
                       tol_deflection_m: float = 1e-5, max_tower_iterations: int = 30) -> tuple[FKResult, FKInfo]:
    """Equilibrium pose of the receiver for given unstretched cable lengths and loads.

    Parameters
    ----------
    plant : Plant with a cable robot.
    unstretched_lengths : (..., m) [m] rope paid out from each exit_m (as IKResult.unstretched_lengths).
    prior_T_W_R : (..., 4, 4) a nearby pose to start from (the previous step's); None: a
        straight-cable least-squares fit of the lengths (geometric_prior).
    external_wrench : (..., 6) [N, N m] extra load; wind_velocity : (..., 3) [m/s].
    model : "catenary" or "elastic" (straight elastic cables).
    tol_n : stop when |force residual| [N] and |moment residual| [N m] are below this (the
        catenary closures, solved to ~1e-14 m, put a floor of ~1e-8 N under the residual).
    warm_start : the previous step's FKResult (same batch shape): its cable states start the
        catenary solves (saves the cold start; the prior pose is still ``prior_T_W_R``).
    fallback : where Newton fails from the prior, retry once from geometric_prior(prior).
    ea_n : optional (m,) [N] per-cable axial stiffness (default: ``plant.cable.ea_n`` for all).
    linear_mass_kg_per_m : optional (m,) [kg/m] per-cable linear mass (default: the plant's).
    towers : "rigid" or "compliant": the towers with a ``structure`` deflect under their cables
        (cdpr.supports); the exit displacements u solve u = C F(u) by Newton's method, whose
        Jacobian dF/du has the cables' stiffness and the receiver's response to the exits' move
        (the wrench Jacobian), to ``tol_deflection_m`` [m] in at most ``max_tower_iterations``;
        ``res.exit_displacement_m`` (..., m, 3) [m] is the deflection found.
    exit_offsets_m : optional (m, 3) [m] displacement of every exit (the same for all poses).

    Returns (FKResult, FKInfo), as the estimators of cabletrack do; ``info.converged`` False with
    an ``info.reason`` when Newton did not reach tol_n.
    """
    if towers not in ("rigid", "compliant"):
        raise ValueError(f"towers must be one of ('rigid', 'compliant'), got {towers!r}")
    kw = dict(external_wrench=external_wrench, wind_velocity=wind_velocity, model=model, tol_n=tol_n,
              max_iterations=max_iterations, fallback=fallback, ea_n=ea_n, linear_mass_kg_per_m=linear_mass_kg_per_m)
    if towers == "compliant":
        return _fk_compliant_towers(plant, unstretched_lengths, prior_T_W_R, kw, warm_start, exit_offsets_m,
                                    tol_deflection_m, max_tower_iterations)
    return _forward_kinematics_fallback(plant, unstretched_lengths, prior_T_W_R, warm_start=warm_start,
                                        exit_offsets_m=exit_offsets_m, **kw)


def _fk_compliant_towers(plant, unstretched_lengths, prior_T_W_R, kw, warm_start, exit_offsets_m, tol_m, max_passes):
    """FK with the exits where the towers' deflection puts them (one pose; see forward_kinematics)."""
    from .supports import exit_displacements, tower_forces

    robot = robot_from_plant(plant, ea_n=kw["ea_n"], linear_mass_kg_per_m=kw["linear_mass_kg_per_m"])
    C, m = robot.exit_flexibility_m_per_n, robot.n_cables
    L = np.asarray(unstretched_lengths, dtype=float)
    if L.shape != (m,) or (prior_T_W_R is not None and np.shape(prior_T_W_R) != (4, 4)):
        raise ValueError(f"towers='compliant' solves one pose: unstretched_lengths ({m},) and prior_T_W_R (4, 4), "
                         f"got {L.shape} and {np.shape(prior_T_W_R)}")
    base = np.zeros((m, 3)) if exit_offsets_m is None else np.asarray(exit_offsets_m, float)
    u = np.zeros((m, 3))
    prior, warm = prior_T_W_R, warm_start
    for k in range(max_passes):
        res, info = _forward_kinematics_fallback(plant, L, prior, warm_start=warm, exit_offsets_m=base + u, **kw)
        if C is None or not bool(info.balanced):
            break
        shifted = robot.with_(exits_m=robot.exits_m + base + u)
        B = attachment_points_world(shifted, res.T_W_R)
        _, e_h = horizontal_frame(shifted, B)
        tan = np.asarray(res.tangent, float)
        u_dir = tan[:, 0:1] * e_h + tan[:, 1:2] * EZ  # the tangent at the exit, toward the receiver
        Te = np.asarray(res.tension_exit, float)
        g = u - exit_displacements(C, tower_forces(Te, u_dir))
        step = float(np.max(np.abs(g)))
        if step <= tol_m:
            break
        G = np.eye(3 * m) - C @ _tower_force_jacobian(shifted, B, L, res, u_dir, kw["model"])
        u = u - np.linalg.solve(G, g.reshape(-1)).reshape(m, 3)
        prior, warm = res.T_W_R, res
    else:
        info.converged = np.asarray(False)
        info.reason = np.asarray(f"the towers' deflection did not settle ({1e3 * step:.3f} mm after {max_passes} passes)")
    res.exit_displacement_m = u
    return res, info


def _tower_force_jacobian(robot, B, L, res, u_dir, model):
    """d(forces on the towers at the exits)/d(exit positions) (3m, 3m) at an FK solution, the receiver
    moving to its new equilibrium: each cable's dF/dB (K, cable_state) with the pose's response
    dx = -J^-1 dg/de (J the wrench Jacobian of the solution)."""
    m = robot.n_cables
    T = np.asarray(res.T_W_R, float)
    st = cable_state(robot, B[None], L[None], np.asarray(res.tangent, float)[None],
                     np.asarray(res.tension_exit, float)[None], model=model,
                     init=None if res.cable_init is None else tuple(np.asarray(x)[None] for x in res.cable_init))
    K = st.K[0]  # (m, 3, 3): d(force on the receiver)/dB = -d/d(exit)
    b = B - T[:3, 3]
    Sb = skew(b)
    dg_de = np.zeros((6, m, 3))  # the wrench on the receiver per exit move
    dg_de[:3] = np.moveaxis(-K, 0, 1)
    dg_de[3:] = np.moveaxis(-Sb @ K, 0, 1)
    dx_de = -np.linalg.solve(np.asarray(res.jacobian, float), dg_de.reshape(6, 3 * m))  # (6, 3m)
    dB_de = np.einsum("mij,jk->mik", np.concatenate([-Sb, np.broadcast_to(np.eye(3), (m, 3, 3))], -1), dx_de)
    E = np.zeros((m, 3, m, 3))
    E[np.arange(m), :, np.arange(m), :] = np.eye(3)
    E = E.reshape(m, 3, 3 * m)
    dFfree = K @ (E - dB_de)  # the cable's pull at its exit: -(force on the receiver) + its weight
    dT = np.einsum("mi,mik->mk", u_dir, dFfree)
    return (dFfree - EZ[None, :, None] * dT[:, None, :]).reshape(3 * m, 3 * m)


def _forward_kinematics_fallback(plant, unstretched_lengths, prior_T_W_R, *, external_wrench=None,
                                 wind_velocity=None, model="catenary", tol_n=1e-7, max_iterations=40,
                                 warm_start=None, fallback=True, ea_n=None, linear_mass_kg_per_m=None,
                                 exit_offsets_m=None):
    """forward_kinematics with the exits rigid (moved by exit_offsets_m), retrying once from the
    straight-cable fit where Newton fails from the prior."""
    props = dict(ea_n=ea_n, linear_mass_kg_per_m=linear_mass_kg_per_m, exit_offsets_m=exit_offsets_m)
    if prior_T_W_R is None:
        prior_T_W_R = geometric_prior(plant, unstretched_lengths)
        fallback = False
    res, info = _forward_kinematics(plant, unstretched_lengths, prior_T_W_R, external_wrench=external_wrench,
                              wind_velocity=wind_velocity, model=model, tol_n=tol_n, max_iterations=max_iterations,
                              warm_start=warm_start, **props)
    bad = ~np.asarray(info.balanced)  # an equilibrium with a slack cable is one: no other start helps
    if fallback and np.any(bad):
        L = np.broadcast_to(np.asarray(unstretched_lengths, float), bad.shape + (np.shape(unstretched_lengths)[-1],))
        P = np.broadcast_to(np.asarray(prior_T_W_R, float), bad.shape + (4, 4))
        sel = lambda x: None if x is None else np.broadcast_to(np.asarray(x, float), bad.shape + np.shape(x)[-1:])[bad]  # noqa: E731
        G = geometric_prior(plant, L[bad], P[bad])
        r2, i2 = _forward_kinematics(plant, L[bad], G, external_wrench=sel(external_wrench),
                                 wind_velocity=sel(wind_velocity), model=model, tol_n=tol_n,
                                 max_iterations=max_iterations, **props)
        better = np.asarray(i2.converged).reshape(-1)
        flat_bad = np.flatnonzero(bad.reshape(-1))[better]
        nb = bad.size
        for dst, new, names in ((res, r2, ("T_W_R", "tensions", "tension_exit", "slack", "jacobian", "tangent")),
                                (info, i2, ("converged", "balanced", "iterations", "residual_force_n", "residual_moment_nm",
                                            "reason"))):
            for name in names:
                a = np.array(getattr(dst, name), copy=True)
                af = a.reshape((nb,) + a.shape[bad.ndim:])
                src = np.asarray(getattr(new, name))
                af[flat_bad] = src.reshape((-1,) + src.shape[1:] if src.ndim > bad.ndim else (-1,))[better] \
                    if src.ndim else src
                setattr(dst, name, af.reshape(a.shape))
        if res.cable_init is not None and r2.cable_init is not None:
            ci = []
            for x, y in zip(res.cable_init, r2.cable_init):
                xf = np.array(x, copy=True).reshape((nb,) + np.shape(x)[bad.ndim:])
                xf[flat_bad] = np.asarray(y)[better]
                ci.append(xf.reshape(np.shape(x)))
            res.cable_init = tuple(ci)
        info.iterations = np.asarray(info.iterations)
    return res, info


def _forward_kinematics(plant, unstretched_lengths, prior_T_W_R, *, external_wrench=None, wind_velocity=None,
                        model: str = "catenary", tol_n: float = 1e-7, max_iterations: int = 40,
                        warm_start: "FKResult | None" = None, ea_n=None,
                        linear_mass_kg_per_m=None, exit_offsets_m=None) -> tuple[FKResult, FKInfo]:
    """Newton from the given prior (see forward_kinematics)."""
    if model not in FK_MODELS:
        raise ValueError(f"model must be one of {FK_MODELS}, got {model!r}")
    robot = robot_from_plant(plant, ea_n=ea_n, linear_mass_kg_per_m=linear_mass_kg_per_m)
    if exit_offsets_m is not None:
        robot = robot.with_(exits_m=robot.exits_m + np.asarray(exit_offsets_m, float))
    L = np.asarray(unstretched_lengths, dtype=float)
    T0 = np.asarray(prior_T_W_R, dtype=float)
    if L.shape[-1:] != (robot.n_cables,):
        raise ValueError(f"unstretched_lengths must have shape (..., {robot.n_cables}), got {L.shape}")
    if T0.shape[-2:] != (4, 4):
        raise ValueError(f"prior_T_W_R must have shape (..., 4, 4), got {T0.shape}")
    batch = np.broadcast_shapes(L.shape[:-1], T0.shape[:-2])
    n = int(np.prod(batch, dtype=int))
    L = np.broadcast_to(L, batch + L.shape[-1:]).reshape(n, -1)
    T = np.broadcast_to(T0, batch + (4, 4)).reshape(n, 4, 4).copy()
    ext = None if external_wrench is None else np.broadcast_to(np.asarray(external_wrench, float), batch + (6,)).reshape(n, 6)
    wind = None if wind_velocity is None else np.broadcast_to(np.asarray(wind_velocity, float), batch + (3,)).reshape(n, 3)
    R, t = T[:, :3, :3].copy(), T[:, :3, 3].copy()

    compiled = _compiled(model)
    if compiled:  # the kernel's load: point loads turning with the receiver, the rest fixed in W
        load_f, load_a = _point_loads(plant)
        w_fixed = np.zeros((n, 6)) if ext is None else np.ascontiguousarray(ext)
        per_cable = kernel_arrays(robot)
        att = np.ascontiguousarray(robot.attachments_m, dtype=float)

    def evaluate(R, t, tangent, t_exit, init):
        """The cables' state, the wrench g (n, 6) and the arms b; J (n, 6, 6) dg/dx where compiled."""
        if compiled and init is not None:
            wf = w_fixed
            if wind is not None:
                wf = wf + np.concatenate([wind_force(plant, R[..., :, 2], wind), np.zeros((n, 3))], -1)
            g, J, b, F, K, c, e_h = _k.catenary_wrench(np.ascontiguousarray(R), np.ascontiguousarray(t), att, L,
                                                       *_warm_arrays(init, L.shape), *per_cable, wf, load_f, load_a)
            zero = np.zeros(L.shape, bool)
            return _catenary_state(robot, F, K, c, e_h, zero, zero, with_catenary=False), g, b, J
        Tm = np.zeros((n, 4, 4))
        Tm[:, :3, :3], Tm[:, :3, 3], Tm[:, 3, 3] = R, t, 1.0
        B = attachment_points_world(robot, Tm)
        b = B - t[:, None, :]
        st = cable_state(robot, B, L, tangent, t_exit, model=model, init=init)
        w = load_wrench(plant, Tm, wind_velocity=wind, external_wrench=ext)
        g = np.concatenate([st.forces.sum(-2), cross(b, st.forces).sum(-2)], -1) + w
        return st, g, b, None

    def jacobian(st, b, R, J):
        if J is not None:
            return J
        forces, arms = _load_terms(plant, R)
        return wrench_jacobian(st, b, forces, arms)

    it = np.zeros(n, int)
    eig = None  # the stiffness's smallest eigenvalue, where the kernel gave it
    init0 = tangent = t_exit = None
    if warm_start is not None and warm_start.cable_init is not None and model == "catenary":
        ws = warm_start.cable_init
        if ws[0].size == L.size:
            init0 = tuple(x.reshape((n,) + x.shape[len(batch):]) for x in map(np.asarray, ws))
            tangent = np.asarray(warm_start.tangent).reshape(n, -1, 2)
            t_exit = np.asarray(warm_start.tension_exit).reshape(n, -1)
    if compiled and wind is None and init0 is not None:  # the hot path: all of it compiled
        R, t, g, J, c, it, _, rf, rm, eig = _k.fk_catenary_solve(np.ascontiguousarray(R), np.ascontiguousarray(t), att, L,
                                                    *_warm_arrays(init0, L.shape), *per_cable, w_fixed, load_f,
                                                    load_a, float(tol_n), int(max_iterations))
        zero = np.zeros(L.shape, bool)
        st = _catenary_state(robot, None, None, c, None, zero, zero, with_catenary=False)
        b, max_iterations = None, 0
    else:
        if tangent is None:
            tangent = chord_tangent(robot, attachment_points_world(robot, T))
            t_exit = np.zeros(L.shape)
        st, g, b, J = evaluate(R, t, tangent, t_exit, init0)
    if compiled and wind is None and max_iterations > 0:  # a cold start: the loop below, compiled
        J = jacobian(st, b, R, J)
        R, t, g, J, c, it, stepped, rf, rm, eig = _k.fk_catenary_newton(
            np.ascontiguousarray(R), np.ascontiguousarray(t), np.ascontiguousarray(g), np.ascontiguousarray(J),
            np.ascontiguousarray(st.columns), att, L, *per_cable, w_fixed, load_f, load_a, float(tol_n),
            int(max_iterations))
        slack0 = np.zeros(L.shape, bool) if stepped else st.slack
        st = _catenary_state(robot, None, None, c, None, slack0, np.zeros(L.shape, int), with_catenary=False)
        max_iterations = 0
    norm = lambda g: np.linalg.norm(g[:, :3], axis=-1) + np.linalg.norm(g[:, 3:], axis=-1)  # noqa: E731
    stopped = np.zeros(n, bool)
    for k in range(max_iterations):
        r = norm(g)
        done = stopped | ((np.linalg.norm(g[:, :3], axis=-1) < tol_n) & (np.linalg.norm(g[:, 3:], axis=-1) < tol_n))
        if np.all(done):
            break
        J = jacobian(st, b, R, J)
        try:
            dxi = -np.linalg.solve(J, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            dxi = -np.einsum("nij,nj->ni", np.linalg.pinv(J), g)
        dxi = np.where(done[:, None], 0.0, dxi)
        # limit steps (0.5 m, 0.2 rad) then backtrack on the residual norm
        s = np.minimum(1.0, np.minimum(0.2 / (np.linalg.norm(dxi[:, :3], axis=-1) + 1e-300),
                                       0.5 / (np.linalg.norm(dxi[:, 3:], axis=-1) + 1e-300)))
        tangent, t_exit, init = st.tangent, st.tension_exit, _init(st)
        for _ in range(10):
            Rn = R_from_rvec(s[:, None] * dxi[:, :3]) @ R
            tn = t + s[:, None] * dxi[:, 3:]
            stn, gn, bn, Jn = evaluate(Rn, tn, tangent, t_exit, init)
            worse = (norm(gn) > r) & ~done & (s > 1e-3)
            if not np.any(worse):
                break
            s = np.where(worse, 0.5 * s, s)
        # at the rounding floor no step helps: stop there
        stopped |= (norm(gn) >= r) & (r < 10 * tol_n)
        R, t, st, g, b, J = Rn, tn, stn, gn, bn, Jn
        it += ~done
    if eig is None:
        rf = np.linalg.norm(g[:, :3], axis=-1)
        rm = np.linalg.norm(g[:, 3:], axis=-1)
        J = jacobian(st, b, R, J)
        # a stable equilibrium has a positive definite stiffness (symmetric part of -dw/dx)
        K = -np.concatenate([J[:, 3:], J[:, :3]], axis=1)
        eig = np.linalg.eigvalsh(0.5 * (K + np.swapaxes(K, -1, -2)))[:, 0]
    balanced = (rf < tol_n * 10) & (rm < tol_n * 10)
    any_slack = st.slack.any(axis=-1)
    converged = balanced & ~any_slack
    stable = eig > 0
    if converged.all() and stable.all():  # the common case: the reasons are all empty
        reason = np.full(converged.shape, "", dtype=_REASON_DTYPE)
    else:
        reason = np.where(converged, "", np.where(any_slack, _SLACK, _NEWTON))
        reason = np.where((~converged) & (rf > 1.0), _NO_EQUILIBRIUM, reason)
        unstable = converged & ~stable
        reason = np.where(unstable, _UNSTABLE, reason)
    converged &= stable
    balanced &= stable
    Tm = np.zeros((n, 4, 4))
    Tm[:, :3, :3], Tm[:, :3, 3], Tm[:, 3, 3] = R, t, 1.0
    sh = lambda x: x.reshape(batch + x.shape[1:])  # noqa: E731
    return (FKResult(T_W_R=sh(Tm), tensions=sh(st.tension_attachment), tension_exit=sh(st.tension_exit),
                     slack=sh(st.slack), jacobian=sh(J),
                     cable_init=None if st.warm is None else tuple(sh(x) for x in _init(st)),
                     tangent=sh(st.tangent)),
            FKInfo(converged=sh(converged), balanced=sh(balanced), iterations=sh(it), residual_force_n=sh(rf), residual_moment_nm=sh(rm),
                   reason=sh(reason.astype(str))))


_SLACK = "a cable is slack at the solution"
_NEWTON = "Newton did not reach the equilibrium tolerance"
_NO_EQUILIBRIUM = "no equilibrium found near the prior pose"
_UNSTABLE = "an unstable equilibrium (the receiver would not stay there)"
_REASON_DTYPE = f"<U{max(map(len, (_SLACK, _NEWTON, _NO_EQUILIBRIUM, _UNSTABLE)))}"  # np.where's promotion of them


def _compiled(model) -> bool:
    """Whether the catenary's compiled evaluation and Newton apply (the numpy loop is the reference
    the tests compare them with, and does the straight elastic cables)."""
    return model == "catenary"


def geometric_prior(plant, unstretched_lengths, start_T_W_R=None) -> np.ndarray:
    """A start pose for FK from the lengths alone: straight cables (no sag, no stretch) fitted by
    least squares (scipy), from ``start_T_W_R`` (default the stow pose, axis vertical).

    unstretched_lengths (..., m) [m]; returns T_W_R (..., 4, 4). Good to a few centimetres to
    decimetres (the sag is left out), which is near enough for forward_kinematics to converge.
    """
    from scipy.optimize import least_squares

    from ..geometry import T_from_rvec_tvec, rvec_from_R

    robot = robot_from_plant(plant)
    L = np.asarray(unstretched_lengths, dtype=float)
    batch = L.shape[:-1]
    Lf = L.reshape(-1, robot.n_cables)
    if start_T_W_R is None:
        start = np.eye(4)
        start[:3, 3] = plant.receiver.stow_position_m
    else:
        start = np.asarray(start_T_W_R, float)
    starts = np.broadcast_to(start, batch + (4, 4)).reshape(-1, 4, 4)
    out = np.empty((len(Lf), 4, 4))
    r = robot.pulley_radius_m
    for i, (Li, S) in enumerate(zip(Lf, starts)):
        def res(x):
            T = T_from_rvec_tvec(x[:3], x[3:])
            B = attachment_points_world(robot, T)
            d = B - robot.exits_m
            chord = np.linalg.norm(d, axis=-1)
            beta = 0.5 * np.pi - np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
            return chord + r * beta - Li
        x0 = np.concatenate([rvec_from_R(S[:3, :3]), S[:3, 3]])
        sol = least_squares(res, x0, method="lm", xtol=1e-10, ftol=1e-10)
        out[i] = T_from_rvec_tvec(sol.x[:3], sol.x[3:])
    return out.reshape(batch + (4, 4))


def _init(st: CableState):
    return st.warm

"""Inverse kinematics with sag: receiver pose -> tensions, unstretched lengths, drum angles, shapes.

For the elastic catenary the statics and the cable shapes are solved together: the cable
forces on the receiver act along each catenary's tangent at its attachment point. A fixed
point alternates (i) the tension distribution with the structure matrix of the current
tangents (statics.distribute_tensions) and (ii) for each cable, the catenary that spans its
pulley exit and attachment point with the chosen tension at the attachment
(catenary.catenary_from_tension_b), which also moves the swivelling pulley's exit point
(geometry.pulley_exit). It stops when the tensions change less than ``tol_n``. The result's
equilibrium residual is evaluated from the final catenaries' end forces.

Models: "catenary" (elastic catenary, Irvine 1981), "elastic" (straight elastic cables:
L0 = chord / (1 + T/EA)), "straight" (straight inextensible: length = chord). All batch over
poses (..., 4, 4) and vectorise over the cables.

References: Irvine 1981 (see catenary.py); N. Riehl et al., "Effects of non-negligible cable mass
on the static behavior of large workspace cable-driven parallel mechanisms", IEEE ICRA 2009;
K. Kozak et al., "Static analysis of cable-driven manipulators with non-negligible cable mass",
IEEE Trans. Robotics 22(3), 2006.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import cross
from . import _kernels as _k
from .catenary import CatenaryResult, catenary_from_tension_b, catenary_result, catenary_spans
from .geometry import (EZ, CableRobot, attachment_points_world, chord_tangent, drum_angles, kernel_arrays,
                       plane_to_world, robot_from_plant, spans, straight_tangent)
from .statics import distribute_tensions, infeasibility_report, load_wrench, structure_matrix
from .supports import exit_displacements, tower_forces

MODELS = ("catenary", "elastic", "straight")
TOWERS = ("rigid", "compliant")


@dataclass
class IKResult:
    """Inverse kinematics of poses (...,) for m cables; arrays (..., m) unless said.

    tensions [N]: tension at the attachment point (what the distribution chose).
    tension_exit [N]: tension where the cable leaves the pulley. horizontal_force [N].
    unstretched_lengths [m]: rope paid out from exit_m (pulley wrap + free cable), unstretched.
    free_lengths [m]: unstretched length of the free cable. chord_lengths [m]: exit to attachment.
    drum_angles [rad]: unstretched_lengths / drum radius.
    exit_points_m, attachment_points_m (..., m, 3) [m] in W. tangent_exit, tangent_attachment
    (..., m, 3): unit tangents (from the pulley toward the receiver). sag_m [m]: largest vertical
    distance below the chord. forces_n (..., m, 3) [N]: cable forces on the receiver.
    wrench (..., 6): the load balanced. feasible (...,) bool and reason (...,) str (which cable
    at which bound, or lengths out of range). residual_n (...,) [N, N m]: |sum of cable wrenches +
    load|. iterations (...,). catenary: the per-cable CatenaryResult (model "catenary").
    exit_displacement_m (..., m, 3) [m]: how far the compliant towers moved each exit (exit_points_m
    include it); tower_iterations (...,): fixed-point passes over the towers; both None with
    ``towers="rigid"``.
    """

    T_W_R: np.ndarray
    model: str
    tensions: np.ndarray
    tension_exit: np.ndarray
    horizontal_force: np.ndarray
    unstretched_lengths: np.ndarray
    free_lengths: np.ndarray
    chord_lengths: np.ndarray
    drum_angles: np.ndarray
    exit_points_m: np.ndarray
    attachment_points_m: np.ndarray
    tangent_exit: np.ndarray
    tangent_attachment: np.ndarray
    forces_n: np.ndarray
    wrench: np.ndarray
    feasible: np.ndarray
    reason: np.ndarray
    residual_n: np.ndarray
    iterations: np.ndarray
    wrap_angle: np.ndarray
    e_h: np.ndarray
    catenary: CatenaryResult | None = None
    exit_displacement_m: np.ndarray | None = None
    tower_iterations: np.ndarray | None = None

    @property
    def sag_m(self) -> np.ndarray:
        if self.catenary is None:
            return np.zeros_like(self.tensions)
        return self.catenary.sag()

    def cable_shapes(self, n: int = 50) -> np.ndarray:
        """Points along each cable in W, (..., m, n, 3) [m], from the pulley exit to the receiver."""
        if self.catenary is None:
            s = np.linspace(0, 1, n)[:, None]
            return self.exit_points_m[..., None, :] + s * (self.attachment_points_m - self.exit_points_m)[..., None, :]
        return plane_to_world(self.exit_points_m, self.e_h, self.catenary.shape(n))


def _forces(cat: CatenaryResult, e_h):
    """Cable forces on the receiver, (..., m, 3): -(H e_h + V_B e_z)."""
    return -(cat.horizontal_force[..., None] * e_h + cat.vertical_force_b[..., None] * EZ)


def _force_derivative(cat: CatenaryResult, e_h):
    """d(force on the receiver)/d(tension at B) at fixed ends, (..., m, 3) [1]."""
    H, VA, L0 = cat.horizontal_force, cat.vertical_force_a, cat.unstretched_length
    w = cat.weight_per_length
    _, _, J = catenary_spans(H, VA, L0, cat.ea, w, jacobian=True)
    VB = VA + w * L0
    TB = np.where(cat.tension_b > 0, cat.tension_b, 1.0)
    M = np.zeros(H.shape + (3, 3))
    M[..., :2, :] = J
    M[..., 2, 0] = H / TB
    M[..., 2, 1] = VB / TB
    M[..., 2, 2] = w * VB / TB
    e3 = np.zeros(H.shape + (3,))
    e3[..., 2] = 1.0
    d = np.linalg.solve(M, e3[..., None])[..., 0]  # d(H, V_A, L0)/dT_B
    dVB = d[..., 1] + w * d[..., 2]
    return -(d[..., 0:1] * e_h + dVB[..., None] * EZ)


def _cable_wrench(F, b):
    return np.concatenate([F.sum(axis=-2), cross(b, F).sum(axis=-2)], axis=-1)


def _tension_bounds(robot: CableRobot, B, tangent):
    """Bounds on the attachment tension: the exit end carries about w * (rise) more."""
    rise = np.maximum(robot.exits_m[..., 2] - B[..., 2], 0.0)
    hi = robot.tension_max_n - robot.weight_per_length_n_m * rise
    lo = np.full_like(hi, robot.tension_min_n)
    return lo, hi


def inverse_kinematics(plant, T_W_R, *, external_wrench=None, wind_velocity=None, model: str = "catenary",
                       tension_reference=None, method: str = "qp", tol_n: float = 1e-3,
                       max_iterations: int = 200, ea_n=None, linear_mass_kg_per_m=None,
                       warm_start: "IKResult | None" = None, tension_floor_n=None, towers: str = "rigid",
                       tol_deflection_m: float = 1e-5, max_tower_iterations: int = 20,
                       exit_offsets_m=None) -> IKResult:
    """Inverse kinematics of the cable robot at poses T_W_R (..., 4, 4) (docs/conventions.md).

    Parameters
    ----------
    plant : Plant with a cable robot (its receiver gives the weight and hoses).
    T_W_R : (..., 4, 4) receiver poses in W.
    external_wrench : (..., 6) [N, N m] extra load (force, moment about the receiver origin) in W.
    wind_velocity : (..., 3) [m/s] wind (where the air goes) in W.
    model : "catenary" | "elastic" | "straight".
    tension_reference : reference tension of the distribution [N] (default midrange).
    method : tension distribution, "qp" (continuous) or "closed_form".
    tol_n : stop when no tension changes by more than this between iterations [N]; the
        equilibrium residual is then far smaller (it is second order in the change).
    ea_n : optional (m,) [N] per-cable axial stiffness (default: ``plant.cable.ea_n`` for all).
    linear_mass_kg_per_m : optional (m,) [kg/m] per-cable linear mass (default: the plant's).
    warm_start : an IKResult of a nearby pose (same batch shape, model "catenary"; e.g. the
        previous control step's): its tensions, tangents and catenaries start the SQP instead of
        the straight-cable pass, which saves most iterations along a trajectory.
    tension_floor_n : optional lower tension bound [N], a scalar or one per pose (...,), instead of
        ``plant.cable.tension_min_n`` (workspace.prestress_capacity bisects on it).
    towers : "rigid" (the exits are the plant's ``exit_m``) or "compliant": the towers with a
        ``structure`` deflect under their cables' pulls (cdpr.supports); receiver, cables and towers
        are solved together by a fixed point on the exit displacements, to ``tol_deflection_m`` [m]
        in at most ``max_tower_iterations`` passes (2 to 3 at mosaic-30m; the tensions follow from
        statics, so the geometry's small change barely moves them). Towers without a structure stay put.
    exit_offsets_m : optional (m, 3) [m] displacement of every exit (the same for all poses), e.g. a
        twin's true exits or a tower's deflection.

    Returns IKResult; infeasible poses are flagged elementwise (feasible False, reason), never NaN.
    """
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    if towers not in TOWERS:
        raise ValueError(f"towers must be one of {TOWERS}, got {towers!r}")
    T = np.asarray(T_W_R, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"T_W_R must have shape (..., 4, 4), got {T.shape}")
    kw = dict(external_wrench=external_wrench, wind_velocity=wind_velocity, model=model,
              tension_reference=tension_reference, method=method, tol_n=tol_n, max_iterations=max_iterations,
              ea_n=ea_n, linear_mass_kg_per_m=linear_mass_kg_per_m, tension_floor_n=tension_floor_n)
    if towers == "compliant":
        return _ik_compliant_towers(plant, T, kw, warm_start, exit_offsets_m, tol_deflection_m, max_tower_iterations)
    return _inverse_kinematics(plant, T, warm_start=warm_start, exit_offsets_m=exit_offsets_m, **kw)


def _ik_compliant_towers(plant, T, kw, warm_start, exit_offsets_m, tol_m, max_passes) -> IKResult:
    """IK with the exits where the towers' deflection puts them: per pose, the fixed point
    u = C F(u) (C the exits' flexibility, F the cables' pulls on the towers at exits moved by u)."""
    robot = robot_from_plant(plant, ea_n=kw["ea_n"], linear_mass_kg_per_m=kw["linear_mass_kg_per_m"])
    C, m = robot.exit_flexibility_m_per_n, robot.n_cables
    base = np.zeros((m, 3)) if exit_offsets_m is None else np.asarray(exit_offsets_m, float)
    batch = T.shape[:-2]
    Tf = T.reshape(-1, 4, 4)
    n = Tf.shape[0]
    ext, wind, floor = kw["external_wrench"], kw["wind_velocity"], kw["tension_floor_n"]
    per_pose = lambda x, size, i: None if x is None else np.broadcast_to(np.asarray(x, float), batch + size).reshape((n,) + size)[i]  # noqa: E731
    out = []
    for i in range(n):
        kwi = dict(kw, external_wrench=per_pose(ext, (6,), i), wind_velocity=per_pose(wind, (3,), i),
                   tension_floor_n=per_pose(floor, (), i))
        u = np.zeros((m, 3))
        warm = warm_start if n == 1 else None
        for k in range(max_passes):
            r = _inverse_kinematics(plant, Tf[i], warm_start=warm, exit_offsets_m=base + u, **kwi)
            if C is None:
                break
            u_new = exit_displacements(C, tower_forces(r.tension_exit, r.tangent_exit))
            step = float(np.max(np.abs(u_new - u)))
            if step <= tol_m:
                break
            u = u_new
            warm = r if bool(r.feasible) else None
        else:
            r.feasible = np.asarray(False)
            r.reason = np.asarray("; ".join(x for x in (str(r.reason), f"the towers' deflection did not settle "
                                                        f"({1e3 * step:.3f} mm after {max_passes} passes)") if x))
        r.exit_displacement_m = u
        r.tower_iterations = np.asarray(k + 1)
        out.append(r)
    return out[0] if n == 1 and batch == () else _stack(out, batch)


def _stack(results, batch):
    """One IKResult of batch shape from single-pose ones."""
    def stack(objs):
        first = objs[0]
        d = {}
        for name, v in first.__dict__.items():
            if isinstance(v, np.ndarray):
                d[name] = np.stack([o.__dict__[name] for o in objs]).reshape(batch + v.shape)
            elif name == "catenary" and v is not None:
                d[name] = stack([o.catenary for o in objs])
            else:
                d[name] = v
        new = object.__new__(type(first))
        new.__dict__.update(d)
        return new
    return stack(results)


def _inverse_kinematics(plant, T, *, external_wrench=None, wind_velocity=None, model: str = "catenary",
                        tension_reference=None, method: str = "qp", tol_n: float = 1e-3,
                        max_iterations: int = 200, ea_n=None, linear_mass_kg_per_m=None,
                        warm_start: "IKResult | None" = None, tension_floor_n=None, exit_offsets_m=None) -> IKResult:
    """inverse_kinematics with the plant's exits (moved by exit_offsets_m), the towers rigid."""
    robot = robot_from_plant(plant, ea_n=ea_n, linear_mass_kg_per_m=linear_mass_kg_per_m)
    if exit_offsets_m is not None:
        robot = robot.with_(exits_m=robot.exits_m + np.asarray(exit_offsets_m, float))
    batch = T.shape[:-2]
    Tf = T.reshape(-1, 4, 4)
    n = Tf.shape[0]
    w_load = load_wrench(plant, Tf, wind_velocity=None if wind_velocity is None else
                         np.broadcast_to(np.asarray(wind_velocity, float), batch + (3,)).reshape(n, 3),
                         external_wrench=None if external_wrench is None else
                         np.broadcast_to(np.asarray(external_wrench, float), batch + (6,)).reshape(n, 6))
    B = attachment_points_world(robot, Tf)  # (n, m, 3)
    b = B - Tf[:, None, :3, 3]
    ea, wl = robot.ea_n, robot.weight_per_length_n_m
    if model == "straight":
        ea = np.inf
    if model != "catenary":
        wl = 0.0
    # straight cables: the exact tangent off the pulley at once (no fixed point), so one tension
    # distribution is final; the catenary starts from the chord
    tangent = chord_tangent(robot, B) if model == "catenary" else straight_tangent(robot, B)
    lo, hi = _tension_bounds(robot, B, tangent)
    if tension_floor_n is not None:
        floor = np.broadcast_to(np.asarray(tension_floor_n, float), batch).reshape(n, 1)
        lo = np.broadcast_to(floor, lo.shape).copy()
    t_ref = (0.5 * (lo + hi) if tension_reference is None
             else np.broadcast_to(np.asarray(tension_reference, float), lo.shape))
    m = robot.n_cables
    t = np.zeros((n, m))
    init = (np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m)))
    it = np.zeros(n, int)
    td_feasible = np.zeros(n, bool)
    td_reason = np.full(n, "", dtype=object)
    act = np.arange(n)  # poses still iterating
    last_change = np.full(n, np.inf)
    cat = None
    warm = warm_start is not None and model == "catenary" and warm_start.catenary is not None
    if warm:
        ws_t = np.asarray(warm_start.tensions, float)
        if ws_t.size != n * m:
            raise ValueError(f"warm_start must be an IKResult of {n} pose(s) of {m} cables, got tensions of "
                             f"shape {ws_t.shape}")
        t = ws_t.reshape(n, m).copy()
        dz_t = np.clip(np.asarray(warm_start.tangent_exit, float)[..., 2].reshape(n, m), -1.0, 1.0)
        tangent = np.stack([np.sqrt(1.0 - dz_t * dz_t), dz_t], axis=-1)
        c = warm_start.catenary
        init = tuple(np.asarray(x, float).reshape(n, m).copy()
                     for x in (c.horizontal_force, c.vertical_force_a, c.unstretched_length))
    compiled = _compiled(model, method, m, wl)
    if compiled:
        # the common case, compiled: the same fixed point as the loop below, pose by pose
        act = _catenary_sqp(robot, B, b, tangent, t, init, warm, w_load, lo, hi, t_ref, tol_n, max_iterations,
                            it, td_feasible, td_reason)
    else:
        for k in range(1 if warm else 0, max_iterations):
            Ba, ba, tan_k = B[act], b[act], tangent[act]
            if model == "catenary" and k > 0:
                # SQP step: linearise each cable's force on the receiver about its current tension,
                # f_i(t) ~ f_i(t_k) + f_i'(t_k) (t - t_k), so the QP keeps its form with A' = [f'; b x f'].
                # Equilibrium holds to second order in the step at once; the remaining iterations
                # only settle the choice within the null space (linear convergence).
                ta = t[act]
                dx, dz, p, beta, e_h = spans(robot, Ba, tan_k)
                cat = catenary_from_tension_b(dx, dz, ta, ea, wl,
                                              initial=tuple(x[act] for x in init) if (k > 1 or warm) else None)
                for x, v in zip(init, (cat.horizontal_force, cat.vertical_force_a, cat.unstretched_length)):
                    x[act] = v
                f0 = _forces(cat, e_h)
                df = _force_derivative(cat, e_h)
                A = structure_matrix(df, ba)
                w_eff = w_load[act] + _cable_wrench(f0 - ta[..., None] * df, ba)
                tangent_now = cat.tangent_a
                res_now = np.linalg.norm(_cable_wrench(f0, ba) + w_load[act], axis=-1)
                settled = (res_now < 1e-8) & (last_change[act] <= tol_n)
            else:
                dx, dz, p, beta, e_h = spans(robot, Ba, tan_k)
                chord = p - Ba
                u = chord / np.linalg.norm(chord, axis=-1, keepdims=True)
                A = structure_matrix(u, ba)
                w_eff = w_load[act]
                tangent_now = np.stack([dx, dz], axis=-1) / np.hypot(dx, dz)[..., None]
            td = distribute_tensions(A, w_eff, lo[act], hi[act], t_ref=t_ref[act], method=method,
                                     names=list(robot.names))
            t_new = np.maximum(td.tensions, 1e-3 * robot.tension_min_n)
            change = np.max(np.abs(t_new - t[act]), axis=-1) if k > 0 else np.full(len(act), np.inf)
            tchange = np.max(np.abs(tangent_now - tan_k) * robot.pulley_radius_m[:, None], axis=(-1, -2))  # [m]
            if model == "catenary" and k > 0:
                # a settled pose keeps the tensions whose catenaries were just checked in balance
                settled &= tchange <= 1e-11
                t_new = np.where(settled[:, None], t[act], t_new)
                tangent_now = np.where(settled[:, None, None], tan_k, tangent_now)
                change = np.where(settled, 0.0, change)
            last_change[act] = change
            if model == "catenary" and k == 0:
                change[:] = np.inf  # the first pass is the straight-cable start
            t[act] = t_new
            tangent[act] = tangent_now
            td_feasible[act] = td.feasible
            td_reason[act] = td.reason
            it[act] += 1
            still = tchange > 1e-11  # straight cables: the tensions follow the tangents, which are exact
            if model == "catenary":
                still = ~settled if k > 0 else np.ones(len(act), bool)
                still &= td.feasible | (k < 8)  # infeasible after the catenaries settled: report it
            act = act[still]
            if act.size == 0:
                break
    td_feasible[act] = False
    td_reason[act] = "the tension distribution did not settle"
    res = None
    if compiled:  # the same steps as below, compiled
        dx, dz, beta, p, e_h, cat, F, res = _k.ik_catenary_final(
            np.ascontiguousarray(B), np.ascontiguousarray(b), np.ascontiguousarray(tangent), np.ascontiguousarray(t),
            np.ascontiguousarray(np.stack(init, axis=-1)), *kernel_arrays(robot), np.ascontiguousarray(w_load))
        cat = catenary_result(dx, dz, robot.ea_n, wl, cat)
    else:
        dx, dz, p, beta, e_h = spans(robot, B, tangent)
    if model == "catenary":
        if not compiled:
            cat = catenary_from_tension_b(dx, dz, t, ea, wl, initial=init)
            F = _forces(cat, e_h)
        free = cat.unstretched_length
        t_exit = cat.tension_a
        Hf = cat.horizontal_force
        t_att = cat.tension_b
        tan_a = cat.tangent_a
        tan_b = cat.tangent_b
    else:
        cat = None
        chord = np.hypot(dx, dz)
        free = chord / (1.0 + t / ea)  # = chord for the inextensible cable (ea = inf)
        F = -t[..., None] * (dx[..., None] * e_h + dz[..., None] * EZ) / chord[..., None]
        t_exit = t_att = t
        Hf = t * dx / chord
        tan_a = tan_b = np.stack([dx, dz], -1) / chord[..., None]
    wrap = robot.pulley_radius_m * beta / (1.0 + t_exit / ea)
    L = free + wrap
    if res is None:
        res = np.linalg.norm(_cable_wrench(F, b) + w_load, axis=-1)
    feasible = td_feasible.copy()
    reason = td_reason.astype(object)
    # the exit end may carry a little more than the linearised bound predicted; lengths in range
    checks = (("a cable exceeds tension_max at its exit", t_exit > robot.tension_max_n * (1 + 1e-9)),
              ("a cable is shorter than length_min", L < robot.length_min_m),
              ("a cable is longer than length_max", L > robot.length_max_m))
    for text, per_cable in checks:
        mask = np.any(per_cable, axis=-1)
        for i in np.where(mask)[0]:
            names = ", ".join(robot.names[j] for j in np.where(per_cable[i])[0])
            reason[i] = "; ".join(x for x in (reason[i], f"{text}: {names}") if x)
        feasible &= ~mask
    if model == "catenary":
        feasible &= np.all(cat.converged, axis=-1)
    ez_ = lambda tan: tan[..., 0:1] * e_h + tan[..., 1:2] * EZ  # noqa: E731
    out = IKResult(T_W_R=Tf, model=model, tensions=t_att, tension_exit=t_exit, horizontal_force=Hf,
                   unstretched_lengths=L, free_lengths=free, chord_lengths=np.linalg.norm(B - p, axis=-1),
                   drum_angles=drum_angles(robot, L), exit_points_m=p, attachment_points_m=B,
                   tangent_exit=ez_(tan_a), tangent_attachment=ez_(tan_b), forces_n=F, wrench=w_load,
                   feasible=feasible, reason=reason.astype(str), residual_n=res, iterations=it,
                   wrap_angle=beta, e_h=e_h, catenary=cat)
    return _reshape(out, batch)


def _compiled(model, method, m, wl) -> bool:
    """Whether the compiled fixed point applies: the catenary with the QP of 8 cables (w > 0); the numpy
    loop does every other case (and is the reference the tests compare the kernels with)."""
    return model == "catenary" and method == "qp" and m == 8 and bool(np.all(np.asarray(wl) > 0))


def _catenary_sqp(robot, B, b, tangent, t, init, warm, w_load, lo, hi, t_ref, tol_n, max_iterations,
                  it, td_feasible, td_reason):
    """_inverse_kinematics' fixed point for the catenary with the QP of 8 cables, compiled
    (_kernels.ik_catenary_sqp): updates tangent, t and init (H, V_A, L0) in place and fills it,
    td_feasible and td_reason (..., as the loop does); returns the poses that did not settle."""
    state = np.ascontiguousarray(np.stack(init, axis=-1))
    tan = np.ascontiguousarray(tangent)
    tt = np.ascontiguousarray(t)
    c = lambda x: np.ascontiguousarray(x, dtype=float)  # noqa: E731
    its, feas, settled, td_t = _k.ik_catenary_sqp(c(B), c(b), tan, tt, state, bool(warm), *kernel_arrays(robot),
                                                  c(w_load), c(lo), c(hi), c(t_ref), float(robot.tension_min_n),
                                                  float(tol_n), int(max_iterations))
    tangent[...], t[...] = tan, tt
    for i, x in enumerate(init):
        x[...] = state[..., i]
    it[...] = its
    td_feasible[...] = feas
    bad = np.flatnonzero(~feas)
    if bad.size:  # the distribution's own report
        td_reason[bad] = infeasibility_report(td_t[bad], lo[bad], hi[bad], list(robot.names))
    return np.flatnonzero(~settled)


def _reshape(r, batch):
    """Give every per-pose array the caller's batch shape."""
    n = int(np.prod(batch, dtype=int))
    d = r.__dict__  # the dataclasses' fields, set in place (the same as setattr, without its calls)
    for name, v in list(d.items()):
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
            d[name] = v.reshape(batch + v.shape[1:])
    if r.catenary is not None:
        d = r.catenary.__dict__
        for name, v in list(d.items()):
            if isinstance(v, np.ndarray) and v.ndim >= 1:
                d[name] = v.reshape(batch + v.shape[1:])
    return r

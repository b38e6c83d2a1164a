"""IK with sag then FK: round trips, equilibrium residuals, Jacobians, stiffness predictions."""

import numpy as np
import pytest

from cabletrack.cdpr import forward_kinematics, inverse_kinematics, stiffness
from cabletrack.cdpr.fk import _load_terms, cable_state, wrench_jacobian
from cabletrack.cdpr.geometry import attachment_points_world, chord_tangent, robot_from_plant
from cabletrack.cdpr.statics import load_wrench
from cabletrack.geometry import R_from_rvec, T_from_Rt, rotation_between, rvec_from_R

SEED = 20261213


def _random_poses(plant, n, rng):
    """Poses of the working volume: centres along the year's aim region, axes tilted up to 60 deg."""
    c = rng.uniform([-6.0, -1.0, 7.0], [6.0, 7.0, 11.0], (n, 3))
    tilt = np.radians(rng.uniform(0, 60, n))
    az = rng.uniform(-np.pi, np.pi, n)
    axis = np.stack([np.sin(tilt) * np.sin(az), np.sin(tilt) * np.cos(az), np.cos(tilt)], -1)
    R = rotation_between(np.broadcast_to([0.0, 0.0, 1.0], (n, 3)), axis)
    return T_from_Rt(R, c)


@pytest.fixture(scope="module")
def ik_random(mosaic):
    rng = np.random.default_rng(SEED)
    T = _random_poses(mosaic, 40, rng)
    r = inverse_kinematics(mosaic, T)
    return T, r


def test_ik_equilibrium_and_bounds(mosaic, ik_random):
    T, r = ik_random
    ok = np.isfinite(r.residual_n)
    assert ok.all()
    # balanced poses: the catenary end forces balance the load to below 1e-6 N
    bal = r.feasible
    assert bal.sum() >= 10, f"seed {SEED}"
    assert r.residual_n[bal].max() < 1e-6
    # force balance computed independently from the reported end forces
    F = r.forces_n[bal]
    b = r.attachment_points_m[bal] - T[bal, None, :3, 3]
    w = load_wrench(mosaic, T[bal])
    tot = np.concatenate([F.sum(1), np.cross(b, F).sum(1)], -1) + w
    assert np.abs(tot).max() < 1e-6
    # tension at the exit = tension at the attachment + w * rise (within T/EA)
    rise = r.exit_points_m[..., 2] - r.attachment_points_m[..., 2]
    wl = mosaic.cable.linear_mass_kg_per_m * 9.80665
    assert np.allclose(r.tension_exit - r.tensions, wl * rise, rtol=5e-3, atol=1e-6)


def test_ik_forces_along_catenary_tangent(ik_random):
    _, r = ik_random
    u = -r.forces_n / np.linalg.norm(r.forces_n, axis=-1, keepdims=True)
    assert np.allclose(u, r.tangent_attachment, atol=1e-12)


def test_ik_models_agree_at_high_tension(mosaic):
    """Straight elastic vs catenary lengths differ by the sag's extra length ~ w^2 dx^2 L / (24 H^2)."""
    T = np.eye(4)
    T[:3, 3] = [0.0, 3.0, 9.0]
    cat = inverse_kinematics(mosaic, T)
    el = inverse_kinematics(mosaic, T, model="elastic")
    st = inverse_kinematics(mosaic, T, model="straight")
    assert cat.feasible and el.feasible and st.feasible
    # straight: the chord (plus pulley wrap)
    assert np.allclose(st.free_lengths, st.chord_lengths, rtol=1e-12)
    # elastic: chord / (1 + T / EA)
    assert np.allclose(el.free_lengths, el.chord_lengths / (1 + el.tensions / mosaic.cable.ea_n), rtol=1e-12)
    # catenary extra length over the chord, Irvine's small-sag estimate (Irvine 1981, eq. 2.21-like)
    c = cat.catenary
    wl = mosaic.cable.linear_mass_kg_per_m * 9.80665
    H = c.horizontal_force
    Lc = np.hypot(c.dx, c.dz)
    est = (wl * c.dx) ** 2 * Lc * (c.dx / Lc) ** 2 / (24 * H ** 2) - Lc * np.mean([c.tension_a, c.tension_b], 0) / mosaic.cable.ea_n
    hi_t = H > 5000
    assert np.allclose(c.unstretched_length[hi_t] - Lc[hi_t], est[hi_t], rtol=0.05, atol=2e-4)


def test_ik_fk_round_trip(mosaic, ik_random):
    T, r = ik_random
    bal = r.feasible
    rng = np.random.default_rng(SEED + 1)
    Tb = T[bal]
    prior = Tb.copy()
    prior[:, :3, :3] = R_from_rvec(rng.normal(size=(len(Tb), 3)) * 0.005) @ Tb[:, :3, :3]
    prior[:, :3, 3] += rng.normal(size=(len(Tb), 3)) * 0.03
    f, info = forward_kinematics(mosaic, r.unstretched_lengths[bal], prior)
    assert info.converged.all(), info.reason
    assert np.abs(f.T_W_R[:, :3, 3] - Tb[:, :3, 3]).max() < 1e-6
    dR = np.einsum("nij,nkj->nik", f.T_W_R[:, :3, :3], Tb[:, :3, :3])
    assert np.linalg.norm(rvec_from_R(dR), axis=-1).max() < 1e-6
    assert info.residual_force_n.max() < 1e-6 and info.residual_moment_nm.max() < 1e-6
    assert np.allclose(f.tensions, r.tensions[bal], rtol=1e-6)


def test_fk_reports_failure(mosaic):
    T = np.eye(4)
    T[:3, 3] = [0.0, 3.0, 9.0]
    r = inverse_kinematics(mosaic, T)
    prior = T.copy()
    prior[:3, 3] += [0.3, -0.2, 0.1]
    f, info = forward_kinematics(mosaic, r.unstretched_lengths, prior, max_iterations=1)
    assert not info.converged and info.reason != "" and info.iterations == 1
    f, info = forward_kinematics(mosaic, r.unstretched_lengths, prior)
    assert info.converged and info.reason == "" and np.allclose(f.T_W_R, T, atol=1e-7)


@pytest.mark.parametrize("model", ["catenary", "elastic"])
def test_wrench_jacobian_central_differences(mosaic, ik_random, model):
    """The analytic d(wrench)/d(pose), the pulley terms included (the straight cable's swivel and
    wrap follow the pose in closed form), against central differences."""
    T, r = ik_random
    robot = robot_from_plant(mosaic)
    i = int(np.argmax(r.feasible))
    T0, L = T[i:i + 1], r.unstretched_lengths[i:i + 1]
    if model == "elastic":
        L = inverse_kinematics(mosaic, T0, model="elastic").unstretched_lengths

    def g(Tm):
        B = attachment_points_world(robot, Tm)
        st = cable_state(robot, B, L, chord_tangent(robot, B), np.zeros((1, 8)), model=model)
        b = B - Tm[:, None, :3, 3]
        w = np.concatenate([st.forces.sum(-2), np.cross(b, st.forces).sum(-2)], -1) + load_wrench(mosaic, Tm)
        return w[0], st, b

    _, st, b = g(T0)
    f, arms = _load_terms(mosaic, T0[:, :3, :3])
    J = wrench_jacobian(st, b, f, arms)[0]
    h = 1e-6
    Jn = np.zeros((6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        Tp, Tm = T0.copy(), T0.copy()
        Tp[:, :3, :3] = R_from_rvec(e[:3]) @ T0[:, :3, :3]
        Tp[:, :3, 3] += e[3:]
        Tm[:, :3, :3] = R_from_rvec(-e[:3]) @ T0[:, :3, :3]
        Tm[:, :3, 3] -= e[3:]
        Jn[:, k] = (g(Tp)[0] - g(Tm)[0]) / (2 * h)
    assert np.allclose(J, Jn, rtol=1e-5, atol=1e-5 * np.abs(Jn).max())


def test_stiffness_predicts_fk_under_small_load(mosaic):
    T = np.eye(4)
    T[:3, :3] = rotation_between([0, 0, 1.0], [0.3, -0.5, 0.81])
    T[:3, 3] = [2.0, 4.0, 9.0]
    r = inverse_kinematics(mosaic, T)
    assert r.feasible
    K = stiffness(mosaic, T, r.unstretched_lengths)
    dF, dM = np.array([40.0, -25.0, 30.0]), np.array([10.0, 15.0, -8.0])
    pred = K.displacement(dF, dM)
    ext = np.concatenate([dF, dM])
    f, info = forward_kinematics(mosaic, r.unstretched_lengths, T, external_wrench=ext)
    assert info.converged
    dt = f.T_W_R[:3, 3] - T[:3, 3]
    dr = rvec_from_R(f.T_W_R[:3, :3] @ T[:3, :3].T)
    moved = np.concatenate([dr, dt])
    assert np.linalg.norm(moved - pred) < 0.01 * np.linalg.norm(pred)
    # and linearity: half the load, half the motion (to second order)
    f2, _ = forward_kinematics(mosaic, r.unstretched_lengths, T, external_wrench=0.5 * ext)
    dt2 = f2.T_W_R[:3, 3] - T[:3, 3]
    assert np.allclose(dt2, 0.5 * dt, rtol=0.02, atol=1e-7)
    assert K.min_eigenvalue_n_m > 0


def test_fk_warm_start_equals_cold_start(mosaic):
    """The twin's loop: each step warm-started from the previous FKResult gives the same poses."""
    from cabletrack.optics import day_trajectory

    _, a = day_trajectory(mosaic, "2026-03-20", step="30s")
    T = a.T_W_R[100:106]
    L = inverse_kinematics(mosaic, T).unstretched_lengths
    f = None
    for i in range(1, len(T)):
        cold, ci = forward_kinematics(mosaic, L[i], T[i - 1])
        f, fi = forward_kinematics(mosaic, L[i], T[i - 1] if f is None else f.T_W_R, warm_start=f)
        assert fi.converged and ci.converged
        assert np.allclose(f.T_W_R, cold.T_W_R, atol=1e-9) and np.allclose(f.T_W_R, T[i], atol=1e-7)


def test_fk_without_prior_and_from_far_prior(mosaic, ik_random):
    """No prior: a straight-cable fit of the lengths starts Newton; a far prior (the stow pose)
    falls back to it, and an unstable equilibrium is never reported as converged."""
    T, r = ik_random
    ok = np.where(r.feasible)[0][:6]
    f, info = forward_kinematics(mosaic, r.unstretched_lengths[ok])
    assert info.converged.all() and np.abs(f.T_W_R - T[ok]).max() < 1e-6
    stow = np.eye(4)
    stow[:3, 3] = mosaic.receiver.stow_position_m
    f, info = forward_kinematics(mosaic, r.unstretched_lengths[ok], stow, max_iterations=60)
    assert np.abs(f.T_W_R[info.converged] - T[ok][info.converged]).max() < 1e-6


def test_per_cable_properties_equal_the_plant_when_all_equal(mosaic):
    """Per-cable EA / linear mass arrays, all equal, give what a plant with that rope gives."""
    from cabletrack.plant import plant_from_dict

    d = mosaic.model_dump()
    d["cable"]["ea_n"] = 0.8 * mosaic.cable.ea_n
    d["cable"]["linear_mass_kg_per_m"] = 1.1 * mosaic.cable.linear_mass_kg_per_m
    other = plant_from_dict(d)
    m = len(mosaic.cables)
    kw = dict(ea_n=np.full(m, other.cable.ea_n), linear_mass_kg_per_m=np.full(m, other.cable.linear_mass_kg_per_m))
    T = _random_poses(mosaic, 4, np.random.default_rng(SEED + 7))
    a, b = inverse_kinematics(other, T), inverse_kinematics(mosaic, T, **kw)
    assert np.abs(a.unstretched_lengths - b.unstretched_lengths).max() < 1e-9
    assert np.abs(a.tensions - b.tensions).max() < 1e-6
    # and it differs from the plant's own rope (the override is used)
    assert np.abs(inverse_kinematics(mosaic, T).unstretched_lengths - b.unstretched_lengths).max() > 1e-3
    fa, _ = forward_kinematics(other, a.unstretched_lengths, T)
    fb, _ = forward_kinematics(mosaic, a.unstretched_lengths, T, **kw)
    assert np.abs(fa.T_W_R - fb.T_W_R).max() < 1e-9
    Ka = stiffness(other, T[0], a.unstretched_lengths[0]).K
    Kb = stiffness(mosaic, T[0], a.unstretched_lengths[0], **kw).K
    assert np.allclose(Ka, Kb, rtol=1e-9, atol=1e-6)
    with pytest.raises(ValueError, match="ea_n"):
        inverse_kinematics(mosaic, T, ea_n=np.ones(m - 1))


def test_ik_fk_round_trip_with_unequal_cables(mosaic):
    """IK then FK with per-cable EA (+-20 %) and linear mass (+-10 %) returns the pose; the nominal
    rope's FK for the same lengths does not (the differences matter at the mm level)."""
    rng = np.random.default_rng(SEED + 8)
    m = len(mosaic.cables)
    ea = mosaic.cable.ea_n * (1 + 0.2 * rng.uniform(-1, 1, m))
    lm = mosaic.cable.linear_mass_kg_per_m * (1 + 0.1 * rng.uniform(-1, 1, m))
    T = _random_poses(mosaic, 12, rng)
    r = inverse_kinematics(mosaic, T, ea_n=ea, linear_mass_kg_per_m=lm)
    ok = r.feasible
    assert ok.sum() >= 4
    assert r.residual_n[ok].max() < 1e-6
    f, info = forward_kinematics(mosaic, r.unstretched_lengths[ok], T[ok], ea_n=ea, linear_mass_kg_per_m=lm)
    assert info.converged.all()
    assert np.abs(f.T_W_R[:, :3, 3] - T[ok, :3, 3]).max() < 1e-6
    assert np.abs(f.T_W_R[:, :3, :3] - T[ok, :3, :3]).max() < 1e-6
    f0, _ = forward_kinematics(mosaic, r.unstretched_lengths[ok], T[ok])
    assert np.linalg.norm(f0.T_W_R[:, :3, 3] - T[ok, :3, 3], axis=-1).max() > 1e-4


def test_ik_warm_start_gives_the_cold_solution(mosaic):
    """IK warm-started from a nearby pose's result converges to the same lengths and tensions."""
    T = _random_poses(mosaic, 6, np.random.default_rng(SEED + 9))
    cold = inverse_kinematics(mosaic, T)
    near = T.copy()
    near[:, :3, 3] += 0.01
    prev = inverse_kinematics(mosaic, near)
    warm = inverse_kinematics(mosaic, T, warm_start=prev)
    ok = cold.feasible
    assert ok.sum() >= 2
    assert np.array_equal(warm.feasible, cold.feasible)
    assert np.abs(warm.unstretched_lengths[ok] - cold.unstretched_lengths[ok]).max() < 1e-8
    assert np.abs(warm.tensions[ok] - cold.tensions[ok]).max() < 1e-2
    assert warm.residual_n[ok].max() < 1e-6
    with pytest.raises(ValueError, match="warm_start"):
        inverse_kinematics(mosaic, T[:2], warm_start=prev)


def test_fk_info_tells_a_slack_cable_from_a_failure(mosaic):
    """Paying one cable out until it goes slack: the receiver hangs on the other seven, an equilibrium
    (FKInfo.balanced) that is not 'converged' (every cable taut) and says why; once slack, more rope
    changes nothing (the same pose and tensions for 2, 5 and 10 cm)."""
    T = np.eye(4)
    T[:3, 3] = np.array(mosaic.receiver.stow_position_m) + [1.0, 2.0, 1.0]
    r = inverse_kinematics(mosaic, T, model="elastic")
    out = []
    for d in (0.02, 0.05, 0.10):
        L = r.unstretched_lengths.copy()
        L[4] += d
        f, info = forward_kinematics(mosaic, L, T, model="elastic")
        assert info.balanced and not info.converged and "slack" in str(info.reason)
        assert f.slack[4] and f.tensions[4] == 0 and info.residual_force_n < 1e-6
        out.append(f)
    assert np.allclose(out[0].T_W_R, out[2].T_W_R, atol=1e-12) and np.allclose(out[0].tensions, out[2].tensions)


def test_compiled_ik_and_fk_equal_the_numpy_loops(mosaic, monkeypatch):
    """The catenary's compiled IK fixed point and FK Newton (cdpr._kernels) against the numpy loops they
    replace (ik._compiled / fk._compiled off), cold and warm-started, with per-cable ropes."""
    from cabletrack.cdpr import fk as fk_mod
    from cabletrack.cdpr import ik as ik_mod

    rng = np.random.default_rng(SEED + 17)
    T = _random_poses(mosaic, 12, rng)
    near = T.copy()
    near[:, :3, 3] += 0.02
    ea = mosaic.cable.ea_n * rng.uniform(0.8, 1.2, 8)
    props = dict(ea_n=ea, linear_mass_kg_per_m=mosaic.cable.linear_mass_kg_per_m * rng.uniform(0.9, 1.1, 8))

    def solve():
        prev = inverse_kinematics(mosaic, near, **props)
        ik = [inverse_kinematics(mosaic, T, **props), inverse_kinematics(mosaic, T, warm_start=prev, **props)]
        L = ik[0].unstretched_lengths + 0.003
        cold, _ = forward_kinematics(mosaic, L, T, **props)
        fk = [cold, forward_kinematics(mosaic, L + 0.001, cold.T_W_R, warm_start=cold, **props)[0]]
        return ik, fk

    compiled = solve()
    monkeypatch.setattr(ik_mod, "_compiled", lambda *a: False)
    monkeypatch.setattr(fk_mod, "_compiled", lambda *a: False)
    ref = solve()
    for a, b in zip(compiled[0], ref[0]):
        assert a.feasible.sum() >= 4 and np.array_equal(a.feasible, b.feasible)
        assert np.array_equal(a.iterations, b.iterations) and np.array_equal(a.reason, b.reason)
        assert np.abs(a.unstretched_lengths - b.unstretched_lengths).max() < 1e-10
        assert np.abs(a.tensions - b.tensions).max() < 1e-5
    for a, b in zip(compiled[1], ref[1]):
        assert np.abs(a.T_W_R - b.T_W_R).max() < 1e-10 and np.abs(a.tensions - b.tensions).max() < 1e-5

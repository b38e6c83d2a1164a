"""cdpr's robot model (the controller's and the twin's interface) in its two cable models.

The straight mode (straight elastic cables with the pulleys) is held against the elastic catenary on
the year's aim poses of mosaic-30m, with the differences the physics of sag allows; and against the
formulas of the straight-cable model the controller used to keep in control/plant_model.py.
"""

import numpy as np
import pandas as pd
import pytest

from cabletrack import cdpr
from cabletrack.cdpr.geometry import robot_from_plant
from cabletrack.cdpr.model import KINEMATICS, CableRobotModel, RobotModel
from cabletrack.cdpr.statics import load_wrench, structure_matrix
from cabletrack.control.safety import stow_pose
from cabletrack.geometry import R_from_rvec
from cabletrack.optics.aim import pose_from_center_axis
from cabletrack.plant import plant_from_dict

SEED = 20261217


@pytest.fixture(scope="module")
def year_poses(mosaic):
    """40 aim poses spread evenly over the trackable poses of 2026 at 15 min steps."""
    from cabletrack.optics import year_trajectory

    _, a = year_trajectory(mosaic, "15min")
    return a.T_W_R[np.linspace(0, len(a) - 1, 40).round().astype(int)]


def _poses(plant, n, rng):
    c = np.array(plant.receiver.stow_position_m) + rng.uniform(-2, 2, (n, 3)) * [1, 1, 0.5] + [0, 0, 2]
    a = np.array([0, 0, 1.0]) + rng.uniform(-0.4, 0.4, (n, 3)) * [1, 1, 0]
    return [pose_from_center_axis(ci, ai) for ci, ai in zip(c, a)]


def _moved(T, rng, rot=0.005, pos=0.03):
    out = np.array(T, dtype=float)
    out[:3, :3] = R_from_rvec(rng.normal(size=3) * rot) @ T[:3, :3]
    out[:3, 3] += rng.normal(size=3) * pos
    return out


@pytest.mark.parametrize("kinematics", list(KINEMATICS))
def test_ik_then_fk_returns_the_pose(mosaic, kinematics):
    """Round trip through the model interface: lengths of the IK, FK from a moved prior -> the pose,
    with its (result, info) pair, in both cable models."""
    rng = np.random.default_rng(SEED)
    m = CableRobotModel(mosaic, kinematics=kinematics)
    assert isinstance(m, RobotModel)  # the Protocol names what the controller and the twin use
    f_W = np.array([80.0, -40.0, 0.0])
    for T in _poses(mosaic, 4, rng):
        ik = m.ik(T, f_W)
        assert ik.feasible, ik.reason
        res, info = m.fk(ik.unstretched_lengths, f_W, _moved(T, rng))
        assert info.converged and info.reason == "" and info.iterations > 0, info.reason
        assert np.abs(res.T_W_R - T).max() < 1e-6
        assert np.allclose(res.tensions, ik.tensions, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("kinematics", list(KINEMATICS))
def test_wrench_matrix_and_compliance_match_finite_differences(mosaic, kinematics):
    """The tension loop's linearisation at the last IK's pose: raising cable i's attachment tension by
    h with its ends fixed changes its force on the receiver by h A[:, i] and its unstretched length by
    -h c_i (central differences of cdpr's one-cable solutions; the straight mode's by Hooke)."""
    T = _poses(mosaic, 1, np.random.default_rng(SEED + 1))[0]
    m = CableRobotModel(mosaic, kinematics=kinematics)
    ik = m.ik(T, np.zeros(3))
    A = m.wrench_matrix(T)
    c = m.compliance(T, ik.unstretched_lengths)
    # the balance: A's force rows along the cable forces; with the IK's tensions A t balances the load
    if kinematics == "straight":
        assert np.linalg.norm(A @ ik.tensions + load_wrench(mosaic, T)) < 1e-6 * np.abs(ik.tensions).sum()
        L, t = ik.unstretched_lengths, ik.tensions
        C = L * (1 + t / m.ea)  # Hooke: the stretched length is fixed by the ends
        h = 1.0
        dL = (C / (1 + (t + h) / m.ea) - C / (1 + (t - h) / m.ea)) / (2 * h)
        assert np.allclose(-c, dL, rtol=1e-9)
    else:
        cat = ik.catenary
        h = 1.0
        up = cdpr.catenary_from_tension_b(cat.dx, cat.dz, ik.tensions + h, cat.ea, cat.weight_per_length)
        dn = cdpr.catenary_from_tension_b(cat.dx, cat.dz, ik.tensions - h, cat.ea, cat.weight_per_length)
        dL0 = (up.unstretched_length - dn.unstretched_length) / (2 * h)
        assert np.allclose(-c, dL0, rtol=1e-5)
        e_h = ik.e_h
        F = lambda r: -(r.horizontal_force[:, None] * e_h + r.vertical_force_b[:, None] * [0, 0, 1.0])  # noqa: E731
        dF = (F(up) - F(dn)) / (2 * h)
        assert np.allclose(A[:3].T, dF, atol=1e-6)


def test_model_needs_cables_and_valid_options(lab, mosaic):
    with pytest.raises(ValueError, match="no cables"):
        CableRobotModel(lab)
    with pytest.raises(ValueError, match="kinematics"):
        CableRobotModel(mosaic, kinematics="rigid")
    with pytest.raises(ValueError, match="tension_margin_n"):
        CableRobotModel(mosaic, tension_margin_n=-1.0)


@pytest.mark.parametrize("kinematics", list(KINEMATICS))
def test_margin_falls_back_to_the_plants_bounds(mosaic, kinematics):
    """A margin that cannot be kept (a 500 N band under tension_max) is a preference, not a limit: the
    IK plans within the plant's own bounds instead, the same plan as without the margin."""
    T = stow_pose(mosaic)
    cab = mosaic.cable
    plain = CableRobotModel(mosaic, kinematics=kinematics).ik(T, np.zeros(3))
    tight = CableRobotModel(mosaic, kinematics=kinematics,
                            tension_margin_n=cab.tension_max_n - cab.tension_min_n - 500.0).ik(T, np.zeros(3))
    assert plain.feasible and tight.feasible
    assert np.allclose(tight.unstretched_lengths, plain.unstretched_lengths, atol=1e-6)
    assert cab.tension_min_n - 1.0 <= tight.tensions.min() and tight.tensions.max() <= cab.tension_max_n + 1.0


def test_small_load_moves_the_receiver_as_the_stiffness_says(mosaic):
    """The straight mode's FK under a small extra force moves the receiver by K^-1 f (cdpr.stiffness)."""
    m = CableRobotModel(mosaic, kinematics="straight")
    T = stow_pose(mosaic)
    L0 = m.ik(T, np.zeros(3)).unstretched_lengths
    f = np.array([30.0, -20.0, 10.0])
    res, info = m.fk(L0, f, T)
    assert info.converged
    dx = cdpr.stiffness(mosaic, T, L0, model="elastic").displacement(force_n=f)
    assert np.allclose(res.T_W_R[:3, 3] - T[:3, 3], dx[3:], rtol=1e-2, atol=1e-9)


# --- the straight mode against the elastic catenary ------------------------------------------------

def test_straight_lengths_differ_from_the_catenary_by_the_sag(mosaic, year_poses):
    """On 40 poses of the year the catenary pays out up to about 0.44 m more rope than the straight
    mode (docs/cdpr.md: up to 0.43 m); what the difference may be is derived, per cable, from:

    * the sag: a cable of weight w per length, horizontal span a and horizontal force H is longer
      than its chord by delta = w^2 a^3 cos(theta) / (24 H^2) (the parabola's arc length to second
      order in the end slope deviation x = w a / (2 H); Irvine 1981, "Cable Structures", sec. 1.3),
      unstretched by 1 + T / EA;
    * the tensions the two distributions chose: L (T_straight - T_cat) / (EA + T) (Hooke);
    * the rope's own weight along the rise dz of the span: the catenary's tension falls by w dz from
      the attachment to the exit, so it stretches L w dz / (2 (EA + T)) less;
    * the pulleys: the catenary leaves its pulley steeper by d_beta, which adds r (d_beta - sin d_beta).

    Left over: the next term of the arc length's series (x^2 / 20 of the sag term for a level span;
    allowed twice that for the inclined ones) and Hooke's second order L (T / EA)^2.
    """
    cat = cdpr.inverse_kinematics(mosaic, year_poses, model="catenary")
    st = cdpr.inverse_kinematics(mosaic, year_poses, model="elastic")
    assert cat.feasible.all() and st.feasible.all()
    robot = robot_from_plant(mosaic)
    w, ea, r = robot.weight_per_length_n_m, robot.ea_n, robot.pulley_radius_m
    c = cat.catenary
    a, dz, H = c.dx, c.dz, c.horizontal_force
    cos = a / np.hypot(a, dz)
    L, tc, ts = cat.unstretched_lengths, cat.tensions, st.tensions
    sag = w ** 2 * a ** 3 * cos / (24 * H ** 2)
    x = w * a / (2 * H)
    d_beta = cat.wrap_angle - st.wrap_angle
    predicted = (sag / (1 + tc / ea) + L * (ts - tc) / (ea + ts) + L * w * dz / (2 * (ea + tc))
                 + r * (d_beta - np.sin(d_beta)))
    allowed = sag * x ** 2 / 10 + L * (np.maximum(tc, ts) / ea) ** 2
    dL = L - st.unstretched_lengths
    assert 0.40 < dL.max() < 0.45  # the size of the effect the straight mode leaves out
    assert np.all(np.abs(dL - predicted) <= allowed), np.abs(dL - predicted).max()
    # the same mode behind the model interface gives the same lengths
    one = CableRobotModel(mosaic, kinematics="straight").ik(year_poses[7], np.zeros(3))
    assert np.allclose(one.unstretched_lengths, st.unstretched_lengths[7], atol=1e-12)


def test_straight_tensions_differ_from_the_catenary_as_the_tangents_turn(mosaic, year_poses):
    """The two modes distribute the same load with structure matrices that differ by the angle phi
    between a catenary's end tangent and its chord (phi = w a cos(theta) / (2 H) to first order: the
    end slope of the sag parabola, checked here to 10 %). For the distribution nearest a reference
    t_ref (the same midrange in both), first-order perturbation of the pseudo-inverse solution
    (Wedin 1973, BIT 13, 217-232: the row spaces turn by at most |dA| / sigma_min) bounds the change:

        |t_straight - t_cat| <= (|dA t_cat| + |dA|_2 |t_cat - t_ref|) / sigma_min(A_straight).

    The tensions differ by up to about 2 kN: the sag changes them far more than the lengths."""
    cat = cdpr.inverse_kinematics(mosaic, year_poses, model="catenary")
    st = cdpr.inverse_kinematics(mosaic, year_poses, model="elastic")
    b = cat.attachment_points_m - year_poses[:, None, :3, 3]
    A_c = structure_matrix(-cat.tangent_attachment, b)
    A_s = structure_matrix(-st.tangent_attachment, st.attachment_points_m - year_poses[:, None, :3, 3])
    robot = robot_from_plant(mosaic)
    w = robot.weight_per_length_n_m
    c = cat.catenary
    phi = np.arccos(np.clip(np.sum(cat.tangent_attachment * st.tangent_attachment, -1), -1, 1))
    phi_parabola = w * c.dx ** 2 / np.hypot(c.dx, c.dz) / (2 * c.horizontal_force)
    assert np.all(np.abs(phi / phi_parabola - 1) < 0.1)
    rise = np.maximum(robot.exits_m[:, 2] - cat.attachment_points_m[..., 2], 0.0)
    t_ref = 0.5 * (robot.tension_min_n + robot.tension_max_n - w * rise)  # ik._tension_bounds' midrange
    dA = A_s - A_c
    tc = cat.tensions
    bound = ((np.linalg.norm(np.einsum("nij,nj->ni", dA, tc), axis=-1)
              + np.linalg.norm(dA, ord=2, axis=(1, 2)) * np.linalg.norm(tc - t_ref, axis=-1))
             / np.linalg.svd(A_s, compute_uv=False)[:, -1])
    dt = np.linalg.norm(st.tensions - tc, axis=-1)
    assert dt.max() > 1000.0
    assert np.all(dt <= bound)


# --- the straight mode against the straight-cable model control used to keep ------------------------

def _old_control_ik(plant, T, t_ref):
    """The formulas of the former control/plant_model.CableRobotModel (no pulleys): chords from each
    exit point to its attachment, the load m g at the centre of mass plus the hoses, the tensions the
    minimum-norm deviation from t_ref that balances it, L0 = chord / (1 + T / EA)."""
    R, p = T[:3, :3], T[:3, 3]
    rb = plant.attachment_points_m @ R.T
    l = plant.exit_points_m - (p + rb)
    d = np.linalg.norm(l, axis=1)
    u = l / d[:, None]
    A = np.vstack([u.T, np.cross(rb, u).T])
    rec = plant.receiver
    g = np.array([0.0, 0.0, -rec.mass_kg * 9.80665])  # standard gravity (CGPM 1901)
    f = g + sum(np.asarray(h.force_n, float) for h in rec.hoses)
    m = np.cross(R @ np.asarray(rec.center_of_mass_m, float), g)
    for h in rec.hoses:
        m = m + np.cross(R @ np.asarray(h.attachment_m, float), np.asarray(h.force_n, float))
    w = np.concatenate([f, m])
    t0 = np.full(len(d), t_ref)
    t = t0 + np.linalg.lstsq(A, -w - A @ t0, rcond=None)[0]
    return d / (1 + t / plant.cable.ea_n), t


def test_straight_mode_without_pulleys_is_the_old_control_model(mosaic, year_poses):
    """With the pulleys' radius set to 0 and the old model's reference tension (the geometric mean of
    the bounds), the straight mode gives the old control copy's lengths and tensions (same geometry,
    load wrench, Hooke and distribution: no bound is active on these poses); with the pulleys it pays
    out up to about 0.15 m more or less rope (the wrap and the moved exit points the old copy left
    out)."""
    d = mosaic.model_dump()
    for c in d["cables"]:
        c["pulley_radius_m"] = 0.0
    bare = plant_from_dict(d)
    cab = mosaic.cable
    t_ref = float(np.sqrt(cab.tension_min_n * cab.tension_max_n))
    r0 = cdpr.inverse_kinematics(bare, year_poses, model="elastic", tension_reference=t_ref)
    old = [_old_control_ik(mosaic, T, t_ref) for T in year_poses]
    L_old, t_old = np.array([o[0] for o in old]), np.array([o[1] for o in old])
    inside = np.all((t_old > cab.tension_min_n) & (t_old < cab.tension_max_n - 2000.0), axis=-1)
    assert inside.sum() >= 30
    assert np.abs(r0.unstretched_lengths - L_old)[inside].max() < 1e-9
    assert np.abs(r0.tensions - t_old)[inside].max() < 1e-6
    with_pulleys = cdpr.inverse_kinematics(mosaic, year_poses, model="elastic", tension_reference=t_ref)
    off = np.abs(with_pulleys.unstretched_lengths - L_old).max()
    assert 0.1 < off < 0.2


def test_model_with_compliant_towers(mosaic, pose_typical):
    from cabletrack.cdpr import CableRobotModel, inverse_kinematics

    m = CableRobotModel(mosaic, towers="compliant")
    r = m.ik(pose_typical, np.zeros(3))
    lib = inverse_kinematics(mosaic, pose_typical, towers="compliant", external_wrench=np.zeros(6))
    assert np.allclose(r.unstretched_lengths, lib.unstretched_lengths, atol=1e-6)
    f, info = m.fk(r.unstretched_lengths, np.zeros(3), pose_typical)
    assert bool(info.converged) and np.abs(f.T_W_R[:3, 3] - pose_typical[:3, 3]).max() < 1e-4
    with pytest.raises(ValueError, match="towers must be one of"):
        CableRobotModel(mosaic, towers="soft")


@pytest.mark.parametrize("towers", ["rigid", "compliant"])
def test_null_space_tension_change_keeps_the_pose(mosaic, year_poses, towers):
    """IK holding t0 + dt (dt in the wrench matrix's null space) at 6 aim poses of the year: the nominal
    model's own FK of those lengths is the same pose to 0.1 mm (the equilibrium did not move), the
    tensions stay within the plant's bounds, and where no bound is near they changed by dt (to the
    catenaries' turn of the wrench matrix: 5 % of the amplitude)."""
    from cabletrack.control.nominal import nominal_model

    mdl = nominal_model(mosaic, "catenary", towers=towers)
    lo, hi = mosaic.cable.tension_min_n, mosaic.cable.tension_max_n
    f0 = np.zeros(3)
    for T in year_poses[::7]:
        r0 = mdl.ik(T, f0)
        N = mdl.null_space(T)
        assert N.shape == (8, 2) and np.allclose(N.T @ N, np.eye(2), atol=1e-12)
        assert np.abs(mdl.wrench_matrix(T) @ N).max() < 1e-9
        for phi in (0.3, 2.2, 4.1):
            v = N @ [np.cos(phi), np.sin(phi)]
            dt = 2000.0 * v / np.abs(v).max()
            r = mdl.ik(T, f0, tension_change_n=dt)
            assert bool(r.feasible)
            assert lo - 1e-6 <= r.tensions.min() and r.tensions.max() <= hi + 1e-6
            fk, info = mdl.fk(r.unstretched_lengths, f0, T)
            assert info.converged
            assert np.linalg.norm(fk.T_W_R[:3, 3] - T[:3, 3]) < 1e-4
            assert np.linalg.norm(fk.T_W_R[:3, 2] - T[:3, 2]) < 1e-5
            free = (r0.tensions + dt > lo + mdl.tension_margin_n + 300) & (r0.tensions + dt < hi - 300)
            if free.all():
                assert np.abs(r.tensions - r0.tensions - dt).max() < 0.05 * 2000.0
        assert mdl.ik(T, f0) is r0  # the plain IK is still the cached one

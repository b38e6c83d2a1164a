"""Compliant towers: the cantilever's flexibility, and IK / FK with the towers deflecting."""

import copy

import numpy as np
import pytest
from scipy.integrate import quad

from cabletrack.cdpr import forward_kinematics, inverse_kinematics
from cabletrack.cdpr.supports import cantilever_flexibility, exit_flexibility, tower_forces
from cabletrack.plant import plant_from_dict

EI, EA = 1.26e9, 1.04e10


def _deflection_by_integration(a, b, ei):
    """Deflection at height a of a clamped cantilever under a unit horizontal force at height b,
    from the moment-curvature law u(a) = int_0^a (a - x) M(x) / EI dx, M(x) = (b - x) for x < b."""
    return quad(lambda x: (a - x) * (b - x) / ei, 0.0, min(a, b))[0]  # M = 0 above the load


def test_cantilever_flexibility_against_integration():
    z = np.array([3.0, 10.0, 20.0])
    C_h, C_v = cantilever_flexibility(z, EI, EA)
    for i, a in enumerate(z):
        for j, b in enumerate(z):
            assert C_h[i, j] == pytest.approx(_deflection_by_integration(a, b, EI), rel=1e-9)
    assert C_h[2, 2] == pytest.approx(20.0 ** 3 / (3 * EI))  # the top: 3 EI / L^3
    assert np.allclose(C_h, C_h.T) and np.allclose(C_v, np.minimum.outer(z, z) / EA)


def test_propped_cantilever():
    # very stiff guys at the top: a propped cantilever; a load at mid-height deflects it by 7 P L^3 / (768 EI)
    L = 20.0
    C_h, _ = cantilever_flexibility(np.array([L / 2, L]), EI, EA, guy_stiffness_n_per_m=1e15)
    assert C_h[0, 0] == pytest.approx(7 * L ** 3 / (768 * EI), rel=1e-6)
    assert abs(C_h[1, 1]) < 1e-14


def _single_cable_towers(mosaic):
    """mosaic-30m with each lower exit on a rigid mast of its own: each compliant tower has one cable."""
    d = copy.deepcopy(mosaic.model_dump())
    for t in list(d["towers"]):
        d["towers"].append(dict(t, name=t["name"] + "-low", structure=None))
    for c in d["cables"]:
        if c["name"].endswith("lower"):
            c["tower"] += "-low"
    return plant_from_dict(d)


def test_rigid_limit_is_the_rigid_result_exactly(mosaic, pose_typical):
    d = copy.deepcopy(mosaic.model_dump())
    for t in d["towers"]:
        t["structure"] = dict(bending_stiffness_n_m2=1e40, axial_stiffness_n=1e40, guy_stiffness_n_per_m=0.0)
    stiff = plant_from_dict(d)
    rigid = inverse_kinematics(mosaic, pose_typical)
    r = inverse_kinematics(stiff, pose_typical, towers="compliant")
    assert np.array_equal(r.unstretched_lengths, rigid.unstretched_lengths)
    assert np.array_equal(r.tensions, rigid.tensions)
    f0, _ = forward_kinematics(mosaic, rigid.unstretched_lengths + 0.01, pose_typical)
    f1, _ = forward_kinematics(stiff, rigid.unstretched_lengths + 0.01, pose_typical, towers="compliant")
    assert np.array_equal(f0.T_W_R, f1.T_W_R)


def test_no_structure_means_rigid(mosaic, pose_typical):
    d = copy.deepcopy(mosaic.model_dump())
    for t in d["towers"]:
        t["structure"] = None
    p = plant_from_dict(d)
    assert exit_flexibility(p) is None
    r = inverse_kinematics(p, pose_typical, towers="compliant")
    assert np.array_equal(r.unstretched_lengths, inverse_kinematics(mosaic, pose_typical).unstretched_lengths)
    assert np.all(r.exit_displacement_m == 0)


def test_one_cable_on_a_spring_deflects_by_f_over_k(mosaic, pose_typical):
    p = _single_cable_towers(mosaic)
    rigid = inverse_kinematics(p, pose_typical, model="straight")
    r = inverse_kinematics(p, pose_typical, model="straight", towers="compliant", tol_deflection_m=1e-9)
    F = tower_forces(r.tension_exit, r.tangent_exit)
    for i, c in enumerate(p.cables):
        u = r.exit_displacement_m[i]
        if c.name.endswith("lower"):
            assert np.all(u == 0)
            continue
        h = c.exit_m[2]  # 20 m above the foot: k = 3 EI / h^3 across, EA / h along the tower
        assert u[:2] == pytest.approx(F[i, :2] * h ** 3 / (3 * EI), abs=1e-9)
        assert u[2] == pytest.approx(F[i, 2] * h / EA, abs=1e-12)
        assert np.linalg.norm(u) > 1e-3  # millimetres: the test means something
    # a straight cable's length changes by the projection of the exit's move on the cable
    t_exit = r.tangent_exit
    dL = r.unstretched_lengths - rigid.unstretched_lengths
    proj = -np.einsum("ij,ij->i", r.exit_displacement_m, t_exit)
    assert np.abs(dL - proj).max() < 5e-5, (dL - proj)


def test_ik_then_fk_round_trip_with_compliant_towers(mosaic, pose_typical):
    r = inverse_kinematics(mosaic, pose_typical, towers="compliant", tol_deflection_m=1e-7)
    assert bool(r.feasible) and int(r.tower_iterations) <= 8
    assert np.abs(r.exit_displacement_m).max() > 1e-3
    F = tower_forces(r.tension_exit, r.tangent_exit)
    u = (exit_flexibility(mosaic) @ F.reshape(-1)).reshape(-1, 3)
    assert np.abs(u - r.exit_displacement_m).max() < 1e-7
    f, info = forward_kinematics(mosaic, r.unstretched_lengths, pose_typical, towers="compliant",
                                 tol_deflection_m=1e-7)
    assert bool(info.converged), info.reason
    assert np.abs(f.T_W_R[:3, 3] - pose_typical[:3, 3]).max() < 1e-5
    assert np.abs(f.T_W_R[:3, :3] - pose_typical[:3, :3]).max() < 1e-6


def test_towers_option_is_checked(mosaic, pose_typical):
    with pytest.raises(ValueError, match="towers must be one of"):
        inverse_kinematics(mosaic, pose_typical, towers="soft")

"""Statics and tension distribution vs independent truths."""

import numpy as np
from scipy.optimize import minimize

from cabletrack.cdpr.statics import air_density, distribute_tensions, load_wrench, structure_matrix, wind_force
from cabletrack.geometry import T_from_Rt, R_from_rvec


def _random_robot(rng, n=4):
    exits = np.array([[20, 20, 20], [-20, 20, 20], [-20, -20, 20], [20, -20, 20]] * 2, float)
    exits[4:, 2] = 18.0
    att = rng.normal(size=(8, 3)) * [0.7, 0.7, 2.0]
    T = T_from_Rt(R_from_rvec(rng.normal(size=(n, 3)) * 0.3), rng.uniform([-3, -3, 8], [3, 3, 12], (n, 3)))
    B = np.einsum("nij,mj->nmi", T[:, :3, :3], att) + T[:, None, :3, 3]
    u = exits - B
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return structure_matrix(u, B - T[:, None, :3, 3])


def test_qp_matches_scipy_slsqp():
    rng = np.random.default_rng(11)
    A = _random_robot(rng, 6)
    w = np.array([0, 0, -6000.0, 0, 0, 0]) + rng.normal(size=(6, 6)) * [300, 300, 300, 200, 200, 200]
    lo, hi = 500.0, 30000.0
    r = distribute_tensions(A, w, lo, hi, t_ref=3000.0)
    for i in range(6):
        if not r.feasible[i]:
            continue
        cons = [{"type": "eq", "fun": lambda t, i=i: A[i] @ t + w[i]}]
        ref = minimize(lambda t: np.sum((t - 3000.0) ** 2), np.full(8, 3000.0), constraints=cons,
                       bounds=[(lo, hi)] * 8, method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
        assert np.allclose(r.tensions[i], ref.x, atol=1e-3 * hi)
        assert r.residual_n[i] < 1e-6
    assert r.feasible.sum() >= 3


def test_compiled_qp_equals_the_numpy_enumeration():
    """8 cables: distribute_tensions' compiled QP (cdpr._kernels.qp_polygon2) against statics._qp_polygon
    (the numpy enumeration of the same candidates), feasible and infeasible loads alike."""
    from cabletrack.cdpr.statics import _qp_polygon

    rng = np.random.default_rng(23)
    A = _random_robot(rng, 40)
    w = np.array([0, 0, -6000.0, 0, 0, 0]) + rng.normal(size=(40, 6)) * [2e3, 2e3, 4e3, 2e3, 2e3, 2e3]
    lo, hi = np.full((40, 8), 500.0), np.full((40, 8), 30000.0)
    tr = rng.uniform(1000, 20000, (40, 8))
    r = distribute_tensions(A, w, lo, hi, t_ref=tr)
    ref = _qp_polygon(A, w, lo, hi, tr)
    assert 0 < r.feasible.sum() < 40  # both kinds are compared
    assert np.allclose(r.tensions, ref, rtol=1e-9, atol=1e-6)


def test_closed_form_equals_qp_when_inside_bounds():
    """w = -A t_true, t_ref = t_true + (a null-space vector): both rules must return t_ref exactly."""
    rng = np.random.default_rng(5)
    A = _random_robot(rng, 4)
    t_true = rng.uniform(5000, 20000, (4, 8))
    w = -np.einsum("nij,nj->ni", A, t_true)
    N = np.linalg.svd(A)[2][:, 6:, :]  # (4, 2, 8)
    t_ref = t_true + np.einsum("nkm,nk->nm", N, rng.normal(size=(4, 2)) * 1000)
    for method in ("qp", "closed_form"):
        r = distribute_tensions(A, w, 500.0, 30000.0, t_ref=t_ref, method=method)
        assert np.all(r.feasible)
        assert np.allclose(r.tensions, t_ref, rtol=1e-9)


def test_infeasible_names_cable_and_bound():
    rng = np.random.default_rng(2)
    A = _random_robot(rng, 1)
    w = np.array([0, 0, -1e6, 0, 0, 0])  # far too heavy
    r = distribute_tensions(A, w, 500.0, 30000.0, names=[f"c{i}" for i in range(8)])
    assert not r.feasible[0]
    assert "above tension_max" in r.reason[0] and "c" in r.reason[0]
    assert r.margin_n[0] < 0


def test_load_wrench_weight_hoses_and_wind(mosaic):
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 9.0]
    w = load_wrench(mosaic, T)
    rec = mosaic.receiver
    hoses = sum(np.array(h.force_n) for h in rec.hoses)
    assert np.allclose(w[:3], [0, 0, -rec.mass_kg * 9.80665] + hoses)
    m_expected = sum(np.cross(h.attachment_m, h.force_n) for h in rec.hoses)
    assert np.allclose(w[3:], m_expected)
    # wind across a vertical cylinder: 0.5 rho Cd L D v^2
    f = wind_force(mosaic, [0, 0, 1.0], [15.0, 0, 0])
    rho = mosaic.site.pressure_pa / (287.05 * (mosaic.site.temperature_c + 273.15))
    assert np.isclose(air_density(mosaic.site), rho)
    assert np.allclose(f, [0.5 * rho * rec.drag_coefficient * rec.length_m * rec.diameter_m * 225, 0, 0])


def test_wind_force_cross_flow_principle(mosaic):
    """Along the axis only the end face drags; at 45 deg each part drags with its own area
    (0.5 rho Cd A |v_part| v_part, the cross-flow principle), so the force is not along the wind."""
    rec = mosaic.receiver
    q = 0.5 * air_density(mosaic.site) * rec.drag_coefficient
    end_area = np.pi * rec.diameter_m ** 2 / 4
    side_area = rec.length_m * rec.diameter_m
    assert np.allclose(wind_force(mosaic, [0, 0, 1.0], [0, 0, -10.0]), [0, 0, -q * end_area * 100])
    s = 10.0 / np.sqrt(2)
    f = wind_force(mosaic, [0, 0, 1.0], [s, 0, s])
    assert np.allclose(f, [q * side_area * s * s, 0, q * end_area * s * s])
    # vectorised over poses and winds, and no force without wind
    axes = np.tile([0, 0, 1.0], (3, 1))
    winds = np.array([[15.0, 0, 0], [0, 0, -10.0], [0, 0, 0]])
    fs = wind_force(mosaic, axes, winds)
    assert fs.shape == (3, 3) and np.allclose(fs[2], 0)
    assert np.allclose(fs[1], [0, 0, -q * end_area * 100])

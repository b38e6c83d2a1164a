"""Elastic catenary vs independent truths: ODE integration, limits, force balance, Jacobians."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cabletrack.cdpr import elastic_catenary
from cabletrack.cdpr.catenary import (catenary_from_tension_b, catenary_spans, straight_elastic_length,
                                      straight_elastic_tension)

W = 1.05 * 9.80665
EA = 1.2e7
CASES = [  # dx, dz, L0: taut, moderate sag, large sag, rising cable, steep, very taut
    (20.0, -10.0, 22.4), (20.0, -10.0, 22.36), (20.0, -10.0, 25.0), (30.0, 5.0, 31.0),
    (2.0, -15.0, 15.2), (20.0, -10.0, 22.3), (25.0, -3.0, 34.0)]


def _ode_end(H, VA, L0, ea, w):
    """Integrate the cable's equilibrium ODE in the Lagrangian coordinate s (independent truth)."""
    def f(s, y):
        _, _, tx, tz = y
        T = np.hypot(tx, tz)
        stretch = 1.0 + T / ea
        return [tx / T * stretch, tz / T * stretch, 0.0, w]
    sol = solve_ivp(f, (0.0, L0), [0.0, 0.0, H, VA], rtol=1e-12, atol=1e-13, method="DOP853")
    return sol.y[:, -1]


@pytest.mark.parametrize("dx,dz,L0", CASES)
def test_closure_agrees_with_ode(dx, dz, L0):
    r = elastic_catenary(dx, dz, L0, EA, W)
    assert r.converged and not r.slack
    x, z, tx, tz = _ode_end(float(r.horizontal_force), float(r.vertical_force_a), L0, EA, W)
    chord = np.hypot(dx, dz)
    assert abs(x - dx) / chord < 1e-9 and abs(z - dz) / chord < 1e-9
    assert abs(tz - r.vertical_force_b) / r.tension_b < 1e-9


@pytest.mark.parametrize("dx,dz,L0", CASES)
def test_vertical_force_balance_is_weight(dx, dz, L0):
    r = elastic_catenary(dx, dz, L0, EA, W)
    assert np.isclose(r.vertical_force_b - r.vertical_force_a, W * L0, rtol=1e-12)
    # the ends' forces on the supports plus the weight sum to zero
    fa = np.array([r.horizontal_force, r.vertical_force_a])
    fb = -np.array([r.horizontal_force, r.vertical_force_b])
    assert np.allclose(fa + fb + [0.0, W * L0], 0.0, atol=1e-9 * r.tension_b)


def test_shape_ends_and_ode_midpoint():
    r = elastic_catenary(20.0, -10.0, 22.4, EA, W)
    p = r.shape(11)
    assert np.allclose(p[0], 0.0) and np.allclose(p[-1], [20.0, -10.0], atol=1e-9)
    x, z, _, _ = _ode_end(float(r.horizontal_force), float(r.vertical_force_a), 22.4 / 2, EA, W)
    assert np.allclose(p[5], [x, z], atol=1e-9)


def test_inextensible_limit():
    """EA -> inf: the inextensible catenary's identity L0^2 - dz^2 = (2 a sinh(dx / 2a))^2, a = H/w."""
    dx, dz, L0 = 20.0, -10.0, 22.6
    r = elastic_catenary(dx, dz, L0, np.inf, W)
    a = r.horizontal_force / W
    assert np.isclose(np.sqrt(L0**2 - dz**2), 2 * a * np.sinh(dx / (2 * a)), rtol=1e-12)
    r_big = elastic_catenary(dx, dz, L0, 1e16, W)
    assert np.isclose(r_big.horizontal_force, r.horizontal_force, rtol=1e-8)


def test_weightless_limit_is_straight_elastic():
    dx, dz, L0 = 20.0, -10.0, 22.35
    T, slack = straight_elastic_tension(dx, dz, L0, EA)
    assert not slack
    r = elastic_catenary(dx, dz, L0, EA, 1e-7)
    assert np.isclose(r.tension_a, T, rtol=1e-6) and np.isclose(r.tension_b, T, rtol=1e-6)
    r0 = elastic_catenary(dx, dz, L0, EA, 0.0)
    assert np.isclose(r0.tension_a, T, rtol=1e-12)
    assert np.isclose(straight_elastic_length(dx, dz, T, EA), L0, rtol=1e-12)


def test_push_and_vertical_cases_are_flagged_not_nan():
    r = elastic_catenary(3.0, -4.0, 5.5, EA, 0.0)  # weightless, longer than the chord: would push
    assert r.slack and r.tension_a == 0.0
    r = elastic_catenary(0.0, -10.0, 9.99, EA, W)  # exactly vertical
    assert r.converged and np.isfinite(r.tension_a) and r.horizontal_force == 0.0
    assert np.isclose(r.tension_a - r.tension_b, W * 9.99)
    r = elastic_catenary(1e-6, -10.0, 9.99, EA, W)  # nearly vertical, taut
    assert r.converged and np.isclose(r.tension_a - r.tension_b, W * 9.99, rtol=1e-4)
    r = elastic_catenary(5.0, -1.0, 40.0, EA, W)  # very large sag
    assert r.converged and np.all(np.isfinite([r.tension_a, r.tension_b]))


def test_jacobian_central_differences():
    rng = np.random.default_rng(3)
    for H, VA, L0 in [(800.0, -500.0, 22.0), (5000.0, 300.0, 30.0), (200.0, -100.0, 10.0)]:
        x0 = np.array([H, VA, L0])
        _, _, J = catenary_spans(H, VA, L0, EA, W, jacobian=True)
        Jn = np.zeros((2, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1e-5 * abs(x0[k])
            p, m = np.array(catenary_spans(*(x0 + e), EA, W)), np.array(catenary_spans(*(x0 - e), EA, W))
            Jn[:, k] = (p - m) / (2 * e[k])
        assert np.allclose(J, Jn, rtol=1e-6, atol=1e-12), rng


def test_batch_and_tension_b_round_trip():
    rng = np.random.default_rng(7)
    dx = rng.uniform(5, 30, 50)
    dz = rng.uniform(-20, 5, 50)
    TB = rng.uniform(500, 30000, 50)
    r = catenary_from_tension_b(dx, dz, TB, EA, W)
    assert np.all(r.converged)
    assert np.allclose(r.tension_b, TB, rtol=1e-9)
    back = elastic_catenary(dx, dz, r.unstretched_length, EA, W)
    assert np.allclose(back.horizontal_force, r.horizontal_force, rtol=1e-8)


def test_random_inputs_never_nan():
    """Seeded sweep over hard cases: near-vertical, very slack, very taut, rising and falling."""
    rng = np.random.default_rng(1234)
    n = 400
    dx = np.concatenate([rng.uniform(0, 1e-3, 50), rng.uniform(0.1, 35, n - 50)])
    dz = rng.uniform(-30, 30, n)
    chord = np.hypot(dx, dz)
    L0 = chord * rng.uniform(0.995, 1.6, n)
    r = elastic_catenary(dx, dz, L0, EA, W)
    for v in (r.horizontal_force, r.vertical_force_a, r.tension_a, r.tension_b):
        assert np.all(np.isfinite(v)), "seed 1234"
    assert np.all(r.converged), "seed 1234"
    ok = r.converged
    assert np.allclose(r.vertical_force_b[ok] - r.vertical_force_a[ok], W * L0[ok], rtol=1e-10)


def test_fast_spans_equal_general():
    from cabletrack.cdpr.catenary import catenary_spans_fast

    rng = np.random.default_rng(99)
    H = rng.uniform(50, 20000, 200)
    VA = rng.uniform(-20000, 5000, 200)
    L0 = rng.uniform(5, 35, 200)
    x, z, J = catenary_spans(H, VA, L0, EA, W, jacobian=True)
    xf, zf, Jf = catenary_spans_fast(H, VA, L0, EA, W)
    assert np.allclose(xf, x, rtol=1e-13, atol=1e-13) and np.allclose(zf, z, rtol=1e-13, atol=1e-13)
    assert np.allclose(Jf, J, rtol=1e-9, atol=1e-15)

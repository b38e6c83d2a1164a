"""Tests of cabletrack.pose.solve: Jacobians, exactness, covariance vs Monte Carlo, validity checks."""

import numpy as np
import pytest

from cabletrack.geometry import exp_so3
from cabletrack.pose.layout import LedLayout
from cabletrack.sim.observations import identified_observations as identified, simulate_observations
from cabletrack.pose.solve import _Problem, crb_covariance, nees, pose_error, solve_pose


def offset(T, dr, dt):
    T2 = T.copy()
    T2[:3, :3] = exp_so3(np.asarray(dr, float)) @ T[:3, :3]
    T2[:3, 3] = T[:3, 3] + dt
    return T2


def test_jacobian_matches_central_differences(cams, layout, pose_typical):
    obs = simulate_observations(cams, layout, pose_typical, np.random.default_rng(0), noise_px=0.0)
    ci, li, uv = identified(cams, obs)
    prob = _Problem(cams, layout.positions_m, ci, li, uv, np.ones(len(uv)))
    R, t = pose_typical[:3, :3], pose_typical[:3, 3]
    r0, valid, J = prob.evaluate(R, t)
    assert valid.all()
    h = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        rp, _, _ = prob.evaluate(exp_so3(d[:3]) @ R, t + d[3:], jac=False)
        rm, _, _ = prob.evaluate(exp_so3(-d[:3]) @ R, t - d[3:], jac=False)
        # r = uv_obs - prediction, so d r / dx = -J
        num = -(rp - rm) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], num, rtol=1e-5, atol=1e-3 * np.abs(num).max())


def test_exact_at_zero_noise_from_a_far_prior(cams, layout, pose_typical):
    obs = simulate_observations(cams, layout, pose_typical, np.random.default_rng(1), noise_px=0.0)
    ci, li, uv = identified(cams, obs)
    T0 = offset(pose_typical, [0.05, -0.04, 0.1], [0.3, -0.2, 0.25])
    res, info = solve_pose(cams, layout.positions_m, ci, li, uv, 0.2, T0)
    e = pose_error(res.T_W_R, pose_typical)
    assert res.valid, res.reason
    assert e["position_m"] < 1e-7 and e["rotation_rad"] < 1e-8
    assert res.rms_px < 1e-5
    assert info.stop == "converged" and info.time_s > 0


def test_covariance_matches_monte_carlo(cams, layout, pose_typical):
    """Reported covariance vs the scatter of 300 solves (noise 0.2 px); NEES mean ~ 6 (6 dof)."""
    rng = np.random.default_rng(2)
    base = simulate_observations(cams, layout, pose_typical, rng, noise_px=0.0)
    ci, li, uv0 = identified(cams, base)
    E, N = [], []
    for _ in range(300):
        uv = uv0 + rng.normal(0, 0.2, uv0.shape)
        res, _ = solve_pose(cams, layout.positions_m, ci, li, uv, 0.2, pose_typical)
        e = pose_error(res.T_W_R, pose_typical)["e"]
        E.append(e)
        N.append(nees(e, res.covariance))
        cov = res.covariance
    E = np.array(E)
    sd_mc = E.std(axis=0)
    sd_rep = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(sd_mc, sd_rep, rtol=0.15)  # 300 samples: sd of sd about 4 %
    assert 5.4 < np.mean(N) < 6.6  # sd of the mean of chi2(6)/300 is 0.2
    crb = crb_covariance(cams, layout.positions_m, ci, li, 0.2, pose_typical)
    np.testing.assert_allclose(np.sqrt(np.diag(crb)), sd_rep, rtol=0.02)  # at the truth: the same bound


def test_one_camera_with_four_or_more_leds(cams, layout, pose_typical):
    rng = np.random.default_rng(3)
    obs = simulate_observations(cams, layout, pose_typical, rng, noise_px=0.2)
    ci, li, uv = identified(cams, obs)
    m = ci == 0
    assert m.sum() >= 4
    res, _ = solve_pose(cams, layout.positions_m, ci[m], li[m], uv[m], 0.2, offset(pose_typical, [0.01, 0, 0], [0.05, 0, 0]))
    assert res.valid, res.reason
    assert res.cameras_used == 1
    e = pose_error(res.T_W_R, pose_typical)["e"]
    assert nees(e, res.covariance) < 22.5  # chi2(6) 0.999 quantile


def test_too_few_leds(cams, layout, pose_typical):
    obs = simulate_observations(cams, layout, pose_typical, np.random.default_rng(4), noise_px=0.2)
    ci, li, uv = identified(cams, obs)
    res, _ = solve_pose(cams, layout.positions_m, ci[:3], li[:3], uv[:3], 0.2, pose_typical)
    assert not res.valid and res.reason.startswith("too few LEDs")
    assert res.to_json()["reason"].startswith("too few LEDs")


def test_wrong_identification_is_invalid(cams, layout, pose_typical):
    """The sun-end ring's ids shifted by one step, the other ring's kept: no rigid pose fits."""
    obs = simulate_observations(cams, layout, pose_typical, np.random.default_rng(5), noise_px=0.2)
    ci, li, uv = identified(cams, obs)
    n = len(layout.ids) // 2   # LEDs per ring: the sun end ring has ids 0 .. n-1
    wrong = np.where(li < n, (li + 1) % n, li)
    res, _ = solve_pose(cams, layout.positions_m, ci, wrong, uv, 0.2, pose_typical)
    assert not res.valid
    assert res.reason.split(":")[0] in ("residuals too high", "too many outliers", "too few LEDs"), res.reason


def test_wrong_identification_in_one_camera_is_rejected(cams, layout, pose_typical):
    """Ids shifted in one camera only: the robust loss drops that camera and the pose stays right."""
    obs = simulate_observations(cams, layout, pose_typical, np.random.default_rng(5), noise_px=0.2)
    ci, li, uv = identified(cams, obs)
    wrong = li.copy()
    m = ci == 0
    n = len(layout.ids) // 2   # LEDs per ring
    wrong[m] = np.where(li[m] < n, (li[m] + 1) % n, n + (li[m] - n + 1) % n)
    res, _ = solve_pose(cams, layout.positions_m, ci, wrong, uv, 0.2, pose_typical)
    assert res.valid, res.reason
    assert not res.inlier[m].any() and res.inlier[~m].all()
    e = pose_error(res.T_W_R, pose_typical)["e"]
    assert nees(e, res.covariance) < 22.5


def test_degenerate_geometry(cams, pose_typical):
    """LEDs all on one line: the rotation about it is unobservable."""
    P = np.array([[0, 0, z] for z in np.linspace(-2, 2, 6)], float)
    lay = LedLayout(P, np.zeros_like(P), np.full(6, np.pi), np.arange(6))
    obs = simulate_observations(cams, lay, pose_typical, np.random.default_rng(6), noise_px=0.2, occlusion=False)
    ci, li, uv = identified(cams, obs)
    res, info = solve_pose(cams, P, ci, li, uv, 0.2, pose_typical)
    assert not res.valid and res.reason.startswith("degenerate geometry")
    assert info.condition > 1e7


def test_gross_outlier_is_rejected(cams, layout, pose_typical):
    obs = simulate_observations(cams, layout, pose_typical, np.random.default_rng(7), noise_px=0.2)
    ci, li, uv = identified(cams, obs)
    uv = uv.copy()
    uv[3] += [40.0, -25.0]
    res, info = solve_pose(cams, layout.positions_m, ci, li, uv, 0.2, pose_typical)
    assert res.valid and not res.inlier[3] and res.inlier.sum() == len(uv) - 1
    assert info.outliers == 1
    assert pose_error(res.T_W_R, pose_typical)["position_m"] < 5 * np.sqrt(np.trace(res.covariance[3:, 3:]))


def test_bad_arguments(cams, layout, pose_typical):
    with pytest.raises(ValueError, match="loss"):
        solve_pose(cams, layout.positions_m, [0] * 4, [0, 1, 2, 3], np.zeros((4, 2)), 0.2, pose_typical, loss="l1")
    with pytest.raises(ValueError, match="same length"):
        solve_pose(cams, layout.positions_m, [0] * 3, [0, 1, 2, 3], np.zeros((4, 2)), 0.2, pose_typical)
    with pytest.raises(ValueError, match="camera_index"):
        solve_pose(cams, layout.positions_m, [0, 0, 0, 99], [0, 1, 2, 3], np.zeros((4, 2)), 0.2, pose_typical)


def test_pose_error_recovers_the_perturbation(pose_typical):
    e_true = np.array([1e-3, -2e-3, 0.5e-3, 0.01, -0.02, 0.03])
    e = pose_error(offset(pose_typical, e_true[:3], e_true[3:]), pose_typical)
    np.testing.assert_allclose(e["e"], e_true, atol=1e-12)
    axis = pose_typical[:3, 2]
    np.testing.assert_allclose(e["spin_rad"], abs(e_true[:3] @ axis), atol=1e-12)
    assert nees(e["e"], np.diag([1e-6] * 3 + [1e-4] * 3)) == pytest.approx(np.sum(e_true[:3] ** 2) / 1e-6 + np.sum(e_true[3:] ** 2) / 1e-4)


@pytest.mark.parametrize("loss", ["huber", "cauchy", "linear"])
def test_compiled_loop_gives_the_numpy_loop_s_result(cams, layout, pose_typical, loss, monkeypatch):
    """pose/kernels.py's lm_pinhole (all cameras pinholes) against the numpy loop of solve.py on the
    same frame with two gross outliers: same pose to rounding, same iterations, inliers and chi-square."""
    from cabletrack.camera.models import CameraSet

    rng = np.random.default_rng(5)
    obs = simulate_observations(cams, layout, pose_typical, rng, noise_px=0.2)
    ci, li, uv = identified(cams, obs)
    uv = uv.copy()
    uv[[3, 17]] += [[25.0, -9.0], [-14.0, 30.0]]
    T0 = offset(pose_typical, [0.01, -0.01, 0.02], [0.05, -0.04, 0.03])
    fast = solve_pose(cams, layout.positions_m, ci, li, uv, 0.2, T0, loss=loss)
    monkeypatch.setattr(CameraSet, "pinhole_arrays", lambda self: None)
    slow = solve_pose(cams, layout.positions_m, ci, li, uv, 0.2, T0, loss=loss)
    np.testing.assert_allclose(fast[0].T_W_R, slow[0].T_W_R, atol=1e-12)
    assert fast[1].iterations == slow[1].iterations and fast[1].stop == slow[1].stop
    np.testing.assert_array_equal(fast[0].inlier, slow[0].inlier)
    assert fast[0].valid == slow[0].valid and abs(fast[0].chi2 - slow[0].chi2) < 1e-8 * slow[0].chi2
    if loss != "linear":
        assert fast[0].valid and not fast[0].inlier[[3, 17]].any()

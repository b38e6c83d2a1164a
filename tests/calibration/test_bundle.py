"""Bundle adjustment: Jacobians vs central differences, exact recovery, covariance vs Monte Carlo,
agreement with scipy's least_squares, rigid bodies, robust loss."""

import numpy as np
import pytest

from cabletrack.calibration.bundle import BundleProblem, NetworkIntrinsics, _Problem, bundle_adjust, intrinsics_from_K
from cabletrack.calibration.synthetic import ring_rig
from cabletrack.camera import CameraModel
from cabletrack.geometry import left_jacobian_so3
from cabletrack.geometry.transforms import R_from_rvec, rvec_from_R, rvec_tvec_from_T


def _num_jac(fn, x0, h=1e-6):
    cols = []
    for i in range(len(x0)):
        a, b = x0.copy(), x0.copy()
        a[i] += h
        b[i] -= h
        cols.append((fn(a) - fn(b)) / (2 * h))
    return np.stack(cols, axis=-1)


def _one_camera_problem(model, seed, free):
    """One camera seeing a few points, for the residual Jacobians."""
    from cabletrack.camera import CameraModel

    rng = np.random.default_rng(seed)
    K = np.array([[900.0, 0.0, 370.0], [0.0, 909.0, 240.0], [0.0, 0.0, 1.0]])
    dist = {"pinhole": [-0.2, 0.08, 0.002, -0.001, -0.01], "fisheye": [0.02, -0.005, 0.001, 0.0002],
            "omnidir": [-0.12, 0.01, 0.003]}[model]
    if model != "pinhole":
        K = np.array([[300.0, 0.0, 370.0], [0.0 if model == "fisheye" else -0.9, 301.0, 240.0], [0, 0, 1.0]])
    cam = CameraModel("c", model, 752, 480, K, dist)
    rv = rng.normal(size=(1, 3)) * 0.7
    tv = rng.normal(size=(1, 3))
    Rt = R_from_rvec(rv[0])
    X = (np.array([0.3, -0.2, 4.0]) + rng.normal(size=(6, 3)) * 0.3 - tv) @ Rt  # in front, off axis
    n = len(X)
    prob = BundleProblem(np.zeros(n, int), np.arange(n), np.zeros((n, 2)), np.ones(n), rv, tv, X, None, None,
                         free, (), None, cameras=[cam])
    return prob


@pytest.mark.parametrize("model,free", [("pinhole", ("f", "cx", "cy", "k1", "k2", "p1", "p2", "k3")),
                                        ("pinhole", ("fx", "fy", "skew")),
                                        ("fisheye", ("f", "cx", "cy", "k1", "k2", "k3", "k4")),
                                        ("omnidir", ("fx", "fy", "e", "skew", "b2", "b3", "b4"))])
@pytest.mark.parametrize("seed", [0, 1])
def test_residual_jacobians_central_differences(model, free, seed):
    """The bundle's Jacobians over (rotation vector, translation, free intrinsics) and the point."""
    prob = _one_camera_problem(model, seed, free)
    P = _Problem(prob)
    rv, tv, th, Z = prob.rvec.copy(), prob.tvec.copy(), P.intr.theta.copy(), prob.X.copy()
    r, z, Jc, JX = P.residuals(rv, tv, th, Z, True)
    assert np.all(z > 0)
    x0 = np.zeros(6 + len(free))

    def f_cam(x):
        return P.residuals(rv + x[:3], tv + x[3:6], P.update_intrinsics(th, x[None, 6:]), Z, False)[0].ravel()

    num = _num_jac(f_cam, x0).reshape(len(Z), 2, -1)
    np.testing.assert_allclose(num, Jc, rtol=1e-6, atol=1e-5 * np.abs(Jc).max())
    for k in range(len(Z)):
        def f_pt(v, k=k):
            Z2 = Z.copy()
            Z2[k] = v
            return P.residuals(rv, tv, th, Z2, False)[0][k]
        np.testing.assert_allclose(_num_jac(f_pt, Z[k].copy()), JX[k], rtol=1e-6, atol=1e-6 * np.abs(JX).max())


def _problem_from_rig(rig, *, perturb=0.0, seed=0, free=(), bodies=False):
    o = rig.obs
    rng = np.random.default_rng(seed)
    rv, tv = rvec_tvec_from_T(rig.T_C_W)
    q0, asp = intrinsics_from_K(rig.K, rig.dist)
    q = np.tile(q0, (o.n_cameras, 1))
    X = rig.X_W.copy()
    if perturb:
        rv = rv + rng.normal(scale=0.01 * perturb, size=rv.shape)
        tv = tv + rng.normal(scale=0.05 * perturb, size=tv.shape)
        X = X + rng.normal(scale=0.05 * perturb, size=X.shape)
        q[:, 0] *= 1 + 0.03 * perturb
        rv[0], tv[0] = rvec_tvec_from_T(rig.T_C_W[0])
    ax = int(np.argmax(np.abs(rvec_tvec_from_T(rig.T_C_W[1])[1])))
    tv[1, ax] = rvec_tvec_from_T(rig.T_C_W[1])[1][ax]
    return BundleProblem(o.cam, o.point, o.uv, o.sigma_px, rv, tv, X, q, np.full(o.n_cameras, asp), free, (0,),
                         (1, ax))


def test_exact_recovery_points_and_intrinsics():
    rig = ring_rig(n_cameras=4, n_points=150, dist=(-0.15, 0.05, 0.0, 0.0, 0.0), seed=3)
    prob = _problem_from_rig(rig, perturb=1.0, free=("f", "cx", "cy", "k1", "k2"))
    res, res_info = bundle_adjust(prob, loss="linear", max_iter=100, ftol=1e-15)
    assert res_info.success
    assert np.max(res.error_px) < 1e-6
    rv, tv = rvec_tvec_from_T(rig.T_C_W)
    np.testing.assert_allclose(res.tvec, tv, atol=1e-7)
    np.testing.assert_allclose(res.rvec, rv, atol=1e-9)
    np.testing.assert_allclose(res.q[:, 0], rig.K[0, 0], rtol=1e-9)
    np.testing.assert_allclose(res.q[:, 3:5], np.tile([-0.15, 0.05], (4, 1)), atol=1e-8)
    # the gauge is held: camera 0's pose and camera 1's chosen translation component did not move
    np.testing.assert_array_equal(res.rvec[0], prob.rvec[0])
    np.testing.assert_array_equal(res.tvec[1, prob.scale_camera[1]], prob.tvec[1, prob.scale_camera[1]])


def test_rigid_body_jacobian_and_recovery():
    rng = np.random.default_rng(7)
    rig = ring_rig(n_cameras=4, n_points=1, seed=1)
    L = rng.uniform(-0.4, 0.4, (6, 3))  # body layout [m]
    n_b = 25
    rb = rng.normal(size=(n_b, 3))
    tb = rng.uniform(-0.6, 0.6, (n_b, 3))
    rv, tv = rvec_tvec_from_T(rig.T_C_W)
    q0, asp = intrinsics_from_K(rig.K, rig.dist)
    cam, pt, uv, loc = [], [], [], []
    for b in range(n_b):
        Xw = (R_from_rvec(rb[b]) @ L.T).T + tb[b]
        for c in range(4):
            u, _ = CameraModel("c", "pinhole", 752, 480, rig.K, rig.dist, rig.T_C_W[c]).project(Xw)
            for k in range(6):
                cam.append(c)
                pt.append(b)
                uv.append(u[k])
                loc.append(L[k])
    uv = np.array(uv)
    n = len(cam)
    mk = lambda r_, t_, Xb, Rb: BundleProblem(np.array(cam), np.array(pt), uv, np.ones(n), r_, t_, Xb,
                                              np.tile(q0, (4, 1)), np.full(4, asp), (), (0,), None,
                                              body=np.ones(n_b, bool), body_rvec=Rb, local=np.array(loc))
    prob = mk(rv.copy(), tv.copy(), tb.copy(), rb.copy())
    P = _Problem(prob)
    Z = np.concatenate([tb, rb], axis=1)
    _, _, Jc, JX = P.residuals(rv, tv, np.tile(q0, (4, 1)), Z, True)
    # structure Jacobian of observation 5 (body 0) by central differences
    f = lambda v: P.residuals(rv, tv, np.tile(q0, (4, 1)), np.vstack([v, Z[1:]]), False)[0][5]
    np.testing.assert_allclose(_num_jac(f, Z[0].copy()), JX[5], rtol=1e-5, atol=1e-4)
    g = lambda v: P.residuals(np.vstack([rv[:1], v[None, :3], rv[2:]]), np.vstack([tv[:1], v[None, 3:], tv[2:]]),
                              np.tile(q0, (4, 1)), Z, False)[0][np.flatnonzero(P.cam == 1)[0]]
    np.testing.assert_allclose(_num_jac(g, np.concatenate([rv[1], tv[1]])), Jc[np.flatnonzero(P.cam == 1)[0]],
                               rtol=1e-5, atol=1e-4)
    # exact recovery from a perturbed start; the scale is known from the layout (no scale gauge)
    rv2 = rv + rng.normal(scale=0.01, size=rv.shape)
    tv2 = tv + rng.normal(scale=0.05, size=tv.shape)
    rv2[0], tv2[0] = rv[0], tv[0]
    res, res_info = bundle_adjust(mk(rv2, tv2, tb + 0.03, rb + 0.02), loss="linear", ftol=1e-15, max_iter=100)
    assert np.max(res.error_px) < 1e-6
    np.testing.assert_allclose(res.tvec, tv, atol=1e-7)
    np.testing.assert_allclose(res.body_rvec, rb, atol=1e-7)


def test_covariance_matches_monte_carlo():
    """Predicted camera covariance vs the scatter of 60 noisy solves (Triggs et al. 2000)."""
    base = ring_rig(n_cameras=4, n_points=60, seed=11)
    sigma = 0.5
    est, covs = [], []
    for s in range(60):
        rig = ring_rig(n_cameras=4, n_points=60, seed=11)
        rng = np.random.default_rng(1000 + s)
        rig.obs.uv = rig.obs.uv + rng.normal(scale=sigma, size=rig.obs.uv.shape)
        rig.obs.sigma_px = np.full(rig.obs.n_obs, sigma)
        prob = _problem_from_rig(rig)
        res, res_info = bundle_adjust(prob, loss="linear")
        est.append(np.concatenate([res.rvec[2], res.tvec[2], res.rvec[3], res.tvec[3]]))
        covs.append(res.cov_cameras[2])
    est = np.array(est)
    rv, tv = rvec_tvec_from_T(base.T_C_W)
    err = est[:, :6] - np.concatenate([rv[2], tv[2]])
    C = np.mean(covs, axis=0)
    # normalised squared errors: mean should be 6 (dof); 60 samples -> std of the mean about 0.45
    d2 = np.einsum("ni,ij,nj->n", err, np.linalg.inv(C), err)
    assert 4.5 < d2.mean() < 7.8, d2.mean()
    # per-parameter standard deviations within 30 %
    ratio = err.std(axis=0) / np.sqrt(np.diag(C))
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio


def test_scipy_solvers_agree():
    rig = ring_rig(n_cameras=3, n_points=15, noise_px=0.3, seed=5)
    prob = _problem_from_rig(rig, perturb=0.3, seed=2)
    a, a_info = bundle_adjust(prob, loss="linear", ftol=1e-14)
    b, b_info = bundle_adjust(prob, loss="linear", solver="scipy", max_iter=500, ftol=1e-14, xtol=1e-14)
    c, c_info = bundle_adjust(prob, loss="linear", solver="scipy-dense", max_iter=200, ftol=1e-14, xtol=1e-14)
    for other, other_info in ((b, b_info), (c, c_info)):
        assert other_info.chi2 == pytest.approx(a_info.chi2, rel=1e-6)
        np.testing.assert_allclose(other.tvec, a.tvec, atol=1e-6)
    with pytest.raises(ValueError, match="solver"):
        bundle_adjust(prob, solver="ceres")


def test_robust_loss_resists_outliers():
    rig = ring_rig(n_cameras=4, n_points=120, noise_px=0.2, seed=8)
    rng = np.random.default_rng(3)
    bad = rng.random(rig.obs.n_obs) < 0.05
    rig.obs.uv[bad] += rng.uniform(10, 40, (int(bad.sum()), 2))
    rig.obs.sigma_px = np.full(rig.obs.n_obs, 0.2)
    _, tv = rvec_tvec_from_T(rig.T_C_W)
    errs = {}
    for loss in ("linear", "huber", "cauchy"):
        res, res_info = bundle_adjust(_problem_from_rig(rig), loss=loss, f_scale=2.0, covariance=False)
        errs[loss] = np.abs(res.tvec - tv).max()
    assert errs["huber"] < 0.3 * errs["linear"] and errs["cauchy"] < 0.3 * errs["linear"], errs


def test_projection_matches_cabletrack_camera(mosaic):
    """The default (q, aspect) parametrisation projects as cabletrack.camera's pinhole model."""
    from cabletrack.camera import cameras_from_plant

    rng = np.random.default_rng(0)
    X = rng.uniform([-15, -15, 0], [15, 15, 20], (500, 3))
    for cam in cameras_from_plant(mosaic):
        uv, valid = cam.project(X, within_image=True)
        q, asp = intrinsics_from_K(cam.K, cam.dist)
        ni = NetworkIntrinsics.from_q(q[None], [asp])
        T = cam.T_C_W
        uv2, z = ni.project(ni.theta, np.zeros(len(X), int), np.broadcast_to(T[:3, :3], (len(X), 3, 3)), T[:3, 3], X)
        assert valid.sum() > 100
        np.testing.assert_allclose(uv2[valid], uv[valid], atol=1e-9)

# ---------------------------------------------------------------- lab-1to15: fisheye and omnidir networks
WAND_LOCAL = np.array([[-0.25, 0.0, 0.0], [0.0, 0.0, 0.0], [0.15, 0.08, 0.0]])  # a 3-LED wand, a bent bar [m]


def _omnidir_like(cam):
    """An omnidir camera of about the same field as a fisheye one: Scaramuzza's g(rho) = rho / tan(theta)
    fitted (least squares, b2 b3 b4) to the fisheye's theta(rho) up to 85 degrees."""
    from cabletrack.camera import CameraModel

    th = np.linspace(1e-3, np.radians(85), 200)
    rho = cam.project_camera(np.stack([np.sin(th), 0 * th, np.cos(th)], 1))[0][:, 0] - cam.K[0, 2]
    rho = rho / cam.K[0, 0]
    g = rho / np.tan(th)
    A = np.stack([rho**2, rho**3, rho**4], 1)
    b = np.linalg.lstsq(A, g - 1, rcond=None)[0]
    return CameraModel(cam.name, "omnidir", cam.width, cam.height, cam.K, b, cam.T_C_W)


def _lab_wand(lab, model, seed, n_frames=250, noise_px=0.15):
    """Simulated wand frames in lab-1to15's 2 x 1.4 x 1 m volume seen by its 4 cameras, and the
    bundle problem started from the truth perturbed (2 cm, 10 mrad cameras; 1 cm, 20 mrad wand)."""
    from cabletrack.camera import cameras_from_plant

    cams = cameras_from_plant(lab)
    if model == "omnidir":
        cams = [_omnidir_like(c) for c in cams]
    rng = np.random.default_rng(seed)
    lo, hi = np.array(lab.workspace.min_m), np.array(lab.workspace.max_m)
    tb = rng.uniform(lo + 0.1, hi - 0.1, (n_frames, 3))
    rb = rng.normal(size=(n_frames, 3))
    cam, pt, uv, loc = [], [], [], []
    for b in range(n_frames):
        Xw = WAND_LOCAL @ R_from_rvec(rb[b]).T + tb[b]
        for c, cm in enumerate(cams):
            u, ok = cm.project(Xw, within_image=True)
            for k in np.flatnonzero(ok):
                cam.append(c), pt.append(b), uv.append(u[k]), loc.append(WAND_LOCAL[k])
    uv = np.array(uv) + rng.normal(scale=noise_px, size=(len(uv), 2))
    rv, tv = rvec_tvec_from_T(np.stack([c.T_C_W for c in cams]))
    rv0 = rvec_from_R(R_from_rvec(rng.normal(scale=0.01, size=rv.shape)) @ R_from_rvec(rv))
    tv0 = tv + rng.normal(scale=0.02, size=tv.shape)
    rv0[0], tv0[0] = rv[0], tv[0]  # the datum: camera 0 held at its true pose (the wand gives the scale)
    rb0 = rvec_from_R(R_from_rvec(rng.normal(scale=0.02, size=rb.shape)) @ R_from_rvec(rb))
    n = len(cam)
    prob = BundleProblem(np.array(cam), np.array(pt), uv, np.full(n, noise_px), rv0, tv0,
                         tb + rng.normal(scale=0.01, size=tb.shape), None, None, (), (0,), None,
                         body=np.ones(n_frames, bool), body_rvec=rb0, local=np.array(loc), cameras=cams)
    return cams, prob


def _pose_errors(res, cams):
    """Per camera: centre error [m], orientation error [rad], and e (6,) in the covariance's parameters."""
    out = []
    for c, cm in enumerate(cams):
        R_t, t_t = cm.T_C_W[:3, :3], cm.T_C_W[:3, 3]
        R_e = R_from_rvec(res.rvec[c])
        dr = rvec_from_R(R_e @ R_t.T)  # left perturbation of R_C_W
        # the covariance is over the rotation vector r (R(r + d) = exp([J_l(r) d]x) R(r)) and t
        d = np.linalg.solve(left_jacobian_so3(res.rvec[c]), dr)
        e = np.concatenate([d, res.tvec[c] - t_t])
        centre_e = -R_e.T @ res.tvec[c] + R_t.T @ t_t
        out.append((np.linalg.norm(centre_e), np.linalg.norm(dr), e))
    return out


@pytest.mark.parametrize("model", ["fisheye", "omnidir"])
def test_lab_wand_network_within_1mm_and_0p5mrad_with_consistent_std(lab, model):
    """lab-1to15's 4 cameras (fisheye as the preset; omnidir fitted to them) from a simulated
    3-LED wand, 0.15 px noise, intrinsics known: every camera centre within 1 mm and orientation
    within 0.5 mrad of the truth in the datum of the problem (camera 0 held at its true pose, the
    wand's layout giving the scale), and the reported covariances agree with the errors: the
    normalised squared errors of the 3 free camera poses over 4 seeds (72 degrees of freedom)
    average 1 per degree of freedom within the chi-square's 3-sigma band."""
    nees, worst_c, worst_r = [], 0.0, 0.0
    for seed in range(4):
        cams, prob = _lab_wand(lab, model, seed)
        res, res_info = bundle_adjust(prob, loss="linear")
        assert res_info.success, res_info.stop
        assert res.cameras[1].model == model
        for c, (ec, er, e) in enumerate(_pose_errors(res, cams)):
            worst_c, worst_r = max(worst_c, ec), max(worst_r, er)
            if c:
                nees.append(e @ np.linalg.solve(res.cov_cameras[c][:6, :6], e))
    assert worst_c < 1e-3 and worst_r < 0.5e-3, (worst_c, worst_r)
    dof = 6 * len(nees)
    band = 3 * np.sqrt(2.0 / dof)
    assert abs(np.sum(nees) / dof - 1.0) < band, (np.sum(nees) / dof, nees)


def test_lab_wand_fisheye_with_intrinsics_refined(lab):
    """The same network with every camera's focal length, principal point and k1 k2 refined
    (started 1 % and 3 px off): the intrinsics and the poses come back to within 4 sigma of
    their reported standard deviations, the centres within 2 mm (the orientations are now tied
    to the principal points, 0.1 px of which is 0.3 mrad at f = 323 px)."""
    cams, prob = _lab_wand(lab, "fisheye", 11, n_frames=400)
    rng = np.random.default_rng(5)
    start = [c.with_intrinsics(c.intrinsics + np.r_[c.K[0, 0] * 0.01, c.K[1, 1] * 0.01, rng.normal(0, 3, 2),
                                                    0.0, 0.002, -0.001, 0.0, 0.0]) for c in cams]
    prob.cameras = start
    prob.free_intrinsics = ("f", "cx", "cy", "k1", "k2")
    res, res_info = bundle_adjust(prob, loss="linear")
    assert res_info.success, res_info.stop
    names = ("fx", "cx", "cy", "k1", "k2")
    for c, cm in enumerate(cams):
        got = dict(zip(res.cameras[c].intrinsic_names, res.cameras[c].intrinsics))
        true = dict(zip(cm.intrinsic_names, cm.intrinsics))
        std = np.sqrt(np.diag(res.cov_cameras[c])[6:])
        err = np.array([got[n] - true[n] for n in names])
        assert np.all(np.abs(err) < 4 * std), (c, err, std)
    for c, (ec, er, e) in enumerate(_pose_errors(res, cams)):
        std = np.sqrt(np.diag(res.cov_cameras[c])[:6])
        assert ec < 2e-3 and np.all(np.abs(e) <= 4 * std + 1e-12), (c, ec, e, std)

"""Camera models against OpenCV, central differences, round trips and the MATLAB formulas."""

import math

import cv2
import numpy as np
import pytest

from cabletrack.camera import CameraModel, camera_from_plant, cameras_from_plant, matlab_from_omnidir, omnidir_from_matlab
from cabletrack.geometry import R_from_rvec, T_from_rvec_tvec, rvec_tvec_from_T

K = np.array([[800.0, 0.0, 321.5], [0.0, 790.0, 239.0], [0.0, 0.0, 1.0]])
T = T_from_rvec_tvec([0.1, -0.2, 0.05], [0.1, 0.2, 2.0])
D5 = [-0.21, 0.06, 0.0012, -0.0021, 0.011]
D8 = [0.3, -0.05, 0.0012, -0.0021, 0.011, 0.45, -0.02, 0.004]
KF = np.array([[300.0, 0.0, 640.0], [0.0, 301.0, 512.0], [0.0, 0.0, 1.0]])
DF = [0.02, -0.005, 0.001, 0.0002]
KO = np.array([[300.0, 1.5, 640.0], [-0.9, 299.0, 512.0], [0.0, 0.0, 1.0]])
DO = [-0.12, 0.01, 0.003]


def cams():
    return [CameraModel("p5", "pinhole", 640, 480, K, D5, T),
            CameraModel("p8", "pinhole", 640, 480, K, D8, T),
            CameraModel("f", "fisheye", 1280, 1024, KF, DF, T),
            CameraModel("o", "omnidir", 1280, 1024, KO, DO, T)]


def world_points(cam, n, seed, max_angle=None):
    """Points in W whose camera-frame rays lie inside the valid field, at 0.5 to 5 m."""
    rng = np.random.default_rng(seed)
    tmax = min(cam.theta_max, math.radians(80)) if max_angle is None else max_angle
    th = np.arccos(rng.uniform(math.cos(tmax), 1.0, n))
    ph = rng.uniform(0, 2 * math.pi, n)
    d = rng.uniform(0.5, 5.0, n)
    p_C = d[:, None] * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=1)
    R, t = cam.T_C_W[:3, :3], cam.T_C_W[:3, 3]
    return (p_C - t) @ R, p_C


@pytest.mark.parametrize("which", [0, 1])
def test_pinhole_matches_cv2_project_points(which):
    cam = cams()[which]
    p_W, _ = world_points(cam, 500, 1, max_angle=math.radians(40))
    uv, valid = cam.project(p_W)
    rvec, tvec = rvec_tvec_from_T(T)
    ref = cv2.projectPoints(p_W, rvec, tvec, K, np.array(cam.dist))[0][:, 0]
    assert valid.all()
    assert np.max(np.abs(uv - ref)) < 1e-9


def test_fisheye_matches_cv2_fisheye_project_points():
    cam = cams()[2]
    p_W, _ = world_points(cam, 500, 2, max_angle=math.radians(85))
    uv, valid = cam.project(p_W)
    rvec, tvec = rvec_tvec_from_T(T)
    ref = cv2.fisheye.projectPoints(p_W[:, None], rvec, tvec, KF, np.array(DF))[0][:, 0]
    assert valid.all()
    assert np.max(np.abs(uv - ref)) < 1e-9


@pytest.mark.parametrize("which", range(4))
def test_jacobians_match_central_differences(which):
    cam = cams()[which]
    p_W, _ = world_points(cam, 40, 3 + which)
    uv, valid, Jp, Jx = cam.project(p_W, jacobians=True)
    assert valid.all()
    h = 1e-6
    num_p = np.zeros_like(Jp)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        num_p[..., k] = (cam.project(p_W + e)[0] - cam.project(p_W - e)[0]) / (2 * h)
    R, t = T[:3, :3], T[:3, 3]
    num_x = np.zeros_like(Jx)
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        out = []
        for s in (1, -1):
            Tp = np.eye(4)
            Tp[:3, :3] = R_from_rvec(s * e[:3]) @ R
            Tp[:3, 3] = t + s * e[3:]
            out.append(cam.with_pose(Tp).project(p_W)[0])
        num_x[..., k] = (out[0] - out[1]) / (2 * h)
    scale = np.maximum(1.0, np.abs(Jp).max())
    assert np.max(np.abs(Jp - num_p)) < 1e-5 * scale
    assert np.max(np.abs(Jx - num_x)) < 1e-5 * max(1.0, np.abs(Jx).max())


@pytest.mark.parametrize("which", range(4))
def test_jacobian_on_the_optical_axis(which):
    cam = cams()[which].replace(T_C_W=None)
    p = np.array([0.0, 0.0, 2.0])
    uv, valid, J = cam.project_camera(p, jacobian=True)
    assert valid and np.allclose(uv, cam.K[:2, 2], atol=1e-12)
    h = 1e-6
    num = np.stack([(cam.project_camera(p + e)[0] - cam.project_camera(p - e)[0]) / (2 * h)
                    for e in np.eye(3) * h], axis=-1)
    assert np.max(np.abs(J - num)) < 1e-5 * np.abs(J).max()


@pytest.mark.parametrize("which", range(4))
def test_project_unproject_round_trip(which):
    cam = cams()[which]
    p_W, p_C = world_points(cam, 2000, 7 + which, max_angle=cam.theta_max * (1 - 1e-9))
    uv, valid = cam.project(p_W)
    assert valid.all()
    rays, ok = cam.unproject(uv)
    assert ok.all()
    assert np.max(np.abs(rays - p_C / np.linalg.norm(p_C, axis=1, keepdims=True))) < 1e-9
    # and pixel -> ray -> pixel over the image
    g = np.stack(np.meshgrid(np.linspace(0, cam.width - 1, 41), np.linspace(0, cam.height - 1, 33)), -1).reshape(-1, 2)
    rays, ok = cam.unproject(g)
    uv2, ok2 = cam.project_camera(rays[ok])
    assert ok2.all() and np.max(np.abs(uv2 - g[ok])) < 1e-9


def test_round_trip_at_the_edge_of_a_150_degree_fisheye():
    cam = CameraModel("f150", "fisheye", 1280, 1024, KF, DF, theta_max=math.radians(75))
    assert cam.theta_max == pytest.approx(math.radians(75), abs=1e-12)
    ph = np.linspace(0, 2 * math.pi, 73)
    for th in (math.radians(75), math.radians(74.999), math.radians(60)):
        p = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.full_like(ph, np.cos(th))], 1)
        uv, valid = cam.project_camera(p)
        assert valid.all()
        rays, ok = cam.unproject(uv)
        assert ok.all() and np.max(np.abs(rays - p)) < 1e-9
    # just beyond the edge: not imageable, for projection and for unprojection
    th = math.radians(75.01)
    p = np.array([np.sin(th), 0.0, np.cos(th)])
    uv, valid = cam.project_camera(p)
    assert not valid and np.isnan(uv).all()
    r_edge = cam._kb_thetad(np.array(math.radians(75)))
    assert not cam.unproject(KF[:2, 2] + [KF[0, 0] * r_edge * 1.001, 0.0])[1]


def test_validity_behind_camera_and_beyond_monotonic_radius():
    # r_d = r (1 - 0.3 r^2) peaks at r = 1/sqrt(0.9): beyond it the lens folds back
    cam = CameraModel("barrel", "pinhole", 640, 480, K, [-0.3, 0.0, 0.0, 0.0, 0.0])
    r_peak = 1 / math.sqrt(0.9)
    assert math.tan(cam.theta_max) == pytest.approx(r_peak, rel=1e-9)
    uv, valid = cam.project_camera(np.array([[0.0, 0.0, -1.0], [r_peak * 0.999, 0, 1.0], [r_peak * 1.001, 0, 1.0],
                                             [0.0, 0.0, 0.0], [np.nan, 0.0, 1.0]]))
    assert valid.tolist() == [False, True, False, False, False]
    assert np.isnan(uv[~valid]).all()
    # a pixel beyond the largest distorted radius has no ray
    rd_max = r_peak * (1 - 0.3 * r_peak ** 2)
    rays, ok = cam.unproject(np.array([[K[0, 2] + 800 * rd_max * 1.01, K[1, 2]], [K[0, 2] + 800 * rd_max * 0.99, K[1, 2]]]))
    assert ok.tolist() == [False, True] and np.isnan(rays[0]).all()


def test_omnidir_matches_matlab_formulas():
    a = np.array([350.0, -1.2e-3, 1.0e-6, -2.0e-9])  # MATLAB MappingCoefficients [a0 a2 a3 a4]
    S = np.array([[1.002, 0.001], [-0.0015, 1.0]])
    centre = np.array([641.5, 513.0])  # 1-based, as MATLAB
    cam = omnidir_from_matlab("m", 1280, 1024, a, S, centre)
    back = matlab_from_omnidir(cam)
    assert np.allclose(back["MappingCoefficients"], a, rtol=1e-12)
    assert np.allclose(back["StretchMatrix"], S, rtol=1e-12) and np.allclose(back["DistortionCenter"], centre)
    # MATLAB's imageToWorld direction, independently: [u'; v'] = S^-1 ([u; v] + 1 - centre), ray (u', v', f(rho))
    rng = np.random.default_rng(11)
    uv = rng.uniform([100, 100], [1180, 924], (200, 2))
    s = (uv + 1 - centre) @ np.linalg.inv(S).T
    rho = np.linalg.norm(s, axis=1)
    ray = np.column_stack([s, a[0] + a[1] * rho ** 2 + a[2] * rho ** 3 + a[3] * rho ** 4])
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    rays, ok = cam.unproject(uv)
    assert ok.all() and np.max(np.abs(rays - ray)) < 1e-12
    # projection, independently: the smallest positive root of the polynomial f(rho) r - Z rho = 0
    X = np.array([0.3, -0.2, 0.4])
    m = X[2] / np.hypot(X[0], X[1])
    roots = np.roots([a[3], a[2], a[1], -m, a[0]])
    rr = min(r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0)
    expect = S @ (rr * X[:2] / np.hypot(X[0], X[1])) + centre - 1
    uv1, ok1 = cam.project_camera(X)
    assert ok1 and np.max(np.abs(uv1 - expect)) < 1e-9


def test_omnidir_sees_beyond_90_degrees():
    # a0 = 300 px, f(rho) crossing zero inside the image: rays behind the image plane are imaged
    cam = omnidir_from_matlab("wide", 1280, 1024, [300.0, -1.0 / 600.0, 0.0, 0.0], np.eye(2), [640.5, 512.5])
    assert cam.theta_max > math.radians(95)
    th = math.radians(95)
    p = np.array([math.sin(th), 0.0, math.cos(th)])
    uv, valid = cam.project_camera(p)
    assert valid
    ray, ok = cam.unproject(uv)
    assert ok and np.max(np.abs(ray - p)) < 1e-12
    assert not cam.project_camera(np.array([0.0, 0.0, -1.0]))[1]


def test_bad_inputs_raise_with_the_value():
    with pytest.raises(ValueError, match="unknown model 'kb'"):
        CameraModel("x", "kb", 640, 480, K)
    with pytest.raises(ValueError, match="takes .* got 3"):
        CameraModel("x", "pinhole", 640, 480, K, [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="4 coefficients"):
        CameraModel("x", "fisheye", 640, 480, K, [0.1])
    with pytest.raises(ValueError, match="shape"):
        cams()[0].project(np.zeros((4, 2)))


def test_cameras_from_plant_look_at_projects_to_the_principal_point(mosaic, lab):
    for plant in (mosaic, lab):
        models = cameras_from_plant(plant)
        assert [c.name for c in models] == [c.name for c in plant.cameras]
        for pc, cam in zip(plant.cameras, models):
            uv, valid = cam.project(np.array(pc.look_at_m))
            assert valid and np.allclose(uv, pc.camera_matrix[:2, 2], atol=1e-9)
            assert cam.pose_known and cam.model == pc.model
    one = camera_from_plant(lab.cameras[0])
    assert one.model == "fisheye" and np.allclose(one.dist, lab.cameras[0].distortion_coefficients)


def test_within_image_and_in_image():
    cam = cams()[0].replace(T_C_W=None)
    # a point on the optical axis lands on the principal point; one far to the side lands outside
    p = np.array([[0.0, 0.0, 1.0], [0.9, 0.0, 1.0]])
    uv, valid = cam.project_camera(p)
    assert valid.all() and uv[1, 0] > cam.width
    uv2, valid2 = cam.project_camera(p, within_image=True)
    assert valid2.tolist() == [True, False] and np.isnan(uv2[1]).all()
    assert cam.in_image(np.array([[-0.5, -0.5], [639.5, 479.5], [639.6, 0.0]])).tolist() == [True, True, False]
    assert cam.in_image(np.array([[5.0, 5.0]]), margin_px=10).tolist() == [False]


def test_replace_and_pose_checks():
    cam = cams()[2]
    assert cam.with_pose(np.eye(4)).pose_known and not cam.replace(T_C_W=None).pose_known
    with pytest.raises(ValueError, match="unknown camera attributes"):
        cam.replace(focal=3.0)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="not a rotation"):
        cam.with_pose(bad)
    with pytest.raises(ValueError, match="theta_max"):
        cam.replace(theta_max=4.0)


@pytest.mark.parametrize("which", range(4))
def test_intrinsic_jacobian_matches_central_differences(which):
    cam = cams()[which]
    p_W, _ = world_points(cam, 40, 30 + which)
    uv, valid, Jt = cam.project(p_W, intrinsic_jacobian=True)
    assert valid.all() and Jt.shape == (40, 2, len(cam.intrinsic_names))
    th = cam.intrinsics
    num = np.zeros_like(Jt)
    for k in range(th.size):
        h = 1e-6 * max(1.0, abs(th[k]))
        e = np.zeros(th.size)
        e[k] = h
        num[..., k] = (cam.with_intrinsics(th + e).project(p_W)[0] - cam.with_intrinsics(th - e).project(p_W)[0]) / (2 * h)
    assert np.max(np.abs(Jt - num)) < 1e-5 * max(1.0, np.abs(Jt).max())


def test_intrinsic_names_and_round_trip():
    assert cams()[0].intrinsic_names == ("fx", "fy", "cx", "cy", "skew", "k1", "k2", "p1", "p2", "k3")
    assert cams()[3].intrinsic_names == ("fx", "fy", "cx", "cy", "skew", "e", "b2", "b3", "b4")
    for cam in cams():
        back = cam.with_intrinsics(cam.intrinsics)
        np.testing.assert_array_equal(back.K, cam.K)
        np.testing.assert_array_equal(back.dist, cam.dist)


def test_centre_W_is_the_projection_centre():
    for cam in cams():
        R, t = cam.T_C_W[:3, :3], cam.T_C_W[:3, 3]
        np.testing.assert_allclose(R @ cam.centre_W + t, 0.0, atol=1e-12)


def _mixed_set():
    return cams() + [cams()[0].with_pose(T_from_rvec_tvec([0.0, 0.3, 0.0], [-0.5, 0.0, 3.0]))]


@pytest.mark.parametrize("subset", ["all", "pinhole"])
def test_camera_set_equals_each_camera_model(subset):
    """Moved from tests/pose/test_project.py (the pose solver's batched projection)."""
    from cabletrack.camera import CameraSet

    cs = _mixed_set() if subset == "all" else [c for c in _mixed_set() if c.model == "pinhole"]
    rng = np.random.default_rng(12)
    p = np.column_stack([rng.uniform(-3, 3, 600), rng.uniform(-3, 3, 600), rng.uniform(0, 6, 600)])
    ci = rng.integers(0, len(cs), 600)
    s = CameraSet(cs)
    uv, valid, J, Jx, Jt = s.project(ci, p, jacobian=True, within_image=True, pose_jacobian=True,
                                     intrinsic_jacobian=True)
    np.testing.assert_allclose(s.centres_W, [c.centre_W for c in cs], atol=1e-12)
    for c, cam in enumerate(cs):
        m = ci == c
        u2, v2, J2, Jx2, Jt2 = cam.project(p[m], jacobians=True, within_image=True, intrinsic_jacobian=True)
        np.testing.assert_array_equal(valid[m], v2)
        np.testing.assert_allclose(uv[m][v2], u2[v2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(J[m][v2], J2[v2], rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(Jx[m][v2], Jx2[v2], rtol=1e-10, atol=1e-9)
        nt = Jt2.shape[-1]
        np.testing.assert_allclose(Jt[m][v2][..., :nt], Jt2[v2], rtol=1e-10, atol=1e-9)
        assert np.all(Jt[m][v2][..., nt:] == 0)
        assert v2.sum() > 5

"""Tests of cabletrack.sim.accuracy on mosaic-30m (a sample of the year; the full map is the CLI's)."""

import numpy as np
import pytest

from cabletrack.optics import year_trajectory
from cabletrack.sim.accuracy import accuracy_study, grid_poses, perturb_cameras


@pytest.fixture(scope="module")
def year_sample(mosaic):
    _, a = year_trajectory(mosaic, step="4h")
    return a.T_W_R[::3]


def test_year_sample_meets_the_requirements_and_is_consistent(cams, layout, year_sample):
    st = accuracy_study(cams, layout, year_sample, np.random.default_rng(41), noise_px=0.2)
    s = st.summary()
    assert s["valid"] == s["poses"] > 60
    assert s["position_error_m"]["p95"] < 0.003          # requirement: p95 <= 3 mm
    assert 4.8 < s["nees_mean"] < 7.2                    # ~6 for 6 dof; sd of the mean ~ 0.4 here
    assert 0.7 < s["position_efficiency"] < 1.4          # efficient: MSE ~ CRB
    # the reported sigma is the CRB at the truth, to first order
    np.testing.assert_allclose(st.reported_position_m, st.crb_position_m, rtol=0.05)


def test_working_volume_meets_the_requirements(mosaic, cams, layout):
    """Every pose of the working volume (a 7^3 grid of the box, kept where the robot holds the aimed
    receiver clear of the field) is measured, 3 mm p95 and 0.5 mrad axis p95, NEES about 6."""
    from cabletrack.sim.accuracy import reachable_grid_poses

    T = reachable_grid_poses(mosaic, (7, 7, 7))
    st = accuracy_study(cams, layout, T, np.random.default_rng(45), noise_px=0.2)
    s = st.summary()
    assert s["valid"] == s["poses"] > 40
    assert s["position_error_m"]["p95"] < 0.003
    assert s["axis_error_rad"]["p95"] < 0.0005
    assert 4.0 < s["nees_mean"] < 8.0  # 6 for 6 dof; sd of the mean about 0.5 with ~50 poses


@pytest.mark.slow
def test_calibration_errors_stay_within_10_mm(cams, layout, year_sample):
    rng = np.random.default_rng(42)
    errs = []
    for _ in range(3):
        used = perturb_cameras(cams, rng, position_sigma_m=0.003, rotation_sigma_rad=1e-4)
        st = accuracy_study(cams, layout, year_sample, rng, cameras_used=used, camera_pose_sigma=(1e-4, 0.003))
        assert st.valid.mean() > 0.95
        errs.append(st.position_error_m[st.valid])
    assert np.percentile(np.concatenate(errs), 95) < 0.010


def test_perturb_cameras_magnitudes(cams):
    rng = np.random.default_rng(43)
    dc, dr = [], []
    for _ in range(50):
        for a, b in zip(cams, perturb_cameras(cams, rng, position_sigma_m=0.003, rotation_sigma_rad=1e-4)):
            Ra, Rb = a.T_C_W[:3, :3], b.T_C_W[:3, :3]
            dc.append(-Rb.T @ b.T_C_W[:3, 3] + Ra.T @ a.T_C_W[:3, 3])
            dr.append(np.arccos(np.clip((np.trace(Rb @ Ra.T) - 1) / 2, -1, 1)))
    assert abs(np.std(dc) - 0.003) < 0.0003
    # angle of a 3D Gaussian rotation vector: rms = sqrt(3) sigma
    assert abs(np.sqrt(np.mean(np.square(dr))) - np.sqrt(3) * 1e-4) < 1e-5


def test_grid_poses_aim_at_the_centre_of_curvature(mosaic):
    T = grid_poses(mosaic, (3, 3, 3))
    assert T.shape == (27, 4, 4)
    C = np.array(mosaic.mirror.curvature_center_m)
    p, a = T[:, :3, 3], T[:, :3, 2]
    to_c = (C - p) / np.linalg.norm(C - p, axis=1, keepdims=True)
    low = to_c[:, 2] >= np.sin(np.radians(mosaic.aim.min_elevation_deg))
    np.testing.assert_allclose(a[low], to_c[low], atol=1e-12)
    np.testing.assert_allclose(a[~low], [[0, 0, 1]] * int((~low).sum()), atol=1e-12)


def test_crb_study_scales_with_noise_and_focal_length(cams, layout, year_sample):
    """The bound is linear in the pixel noise, and doubling the focal length is the same as halving it."""
    from cabletrack.sim.accuracy import crb_study

    T = year_sample[::4]
    a = crb_study(cams, layout, T, np.random.default_rng(44), noise_px=0.2, samples=200)
    b = crb_study(cams, layout, T, np.random.default_rng(44), noise_px=0.1, samples=200)
    assert b["axis_p95_rad"] == pytest.approx(a["axis_p95_rad"] / 2, rel=1e-9)
    K = cams[0].K.copy()
    K[0, 0] *= 2
    K[1, 1] *= 2
    long = [c.replace(K=K) for c in cams]  # same principal point: the image crops, fewer LEDs may fit
    c = crb_study(long, layout, T, np.random.default_rng(44), noise_px=0.2, samples=200)
    assert c["poses_below_4_observations"] == 0
    assert c["observations_p50"] <= a["observations_p50"]
    assert c["axis_p95_rad"] < 0.7 * a["axis_p95_rad"]  # 0.52 over the whole year at 2 h; fewer LEDs fit


def test_reachable_grid_is_the_held_part_of_the_box(mosaic):
    """The working volume: a subset of the box's grid, none at the upper exits' height (no cable can
    pull up there), and growing when the wind it must hold against drops (a limit case)."""
    from cabletrack.sim.accuracy import reachable_grid_poses

    box = grid_poses(mosaic, (5, 5, 5))
    held = reachable_grid_poses(mosaic, (5, 5, 5))
    calm = reachable_grid_poses(mosaic, (5, 5, 5), wind_speed_m_s=0.0)
    key = lambda T: {tuple(np.round(t[:3, 3], 9)) for t in T}  # noqa: E731
    assert 0 < len(held) < len(box) and key(held) <= key(box)
    top = max(c.exit_m[2] for c in mosaic.cables)
    assert np.all(held[:, 2, 3] < top)
    assert key(held) <= key(calm)
    # the receiver's ends clear the field: the mirror end of an aimed receiver is the lower one
    from cabletrack.optics import field_height

    low_end = held[:, :3, 3] - 0.5 * mosaic.receiver.length_m * held[:, :3, 2]
    assert np.all(low_end[:, 2] - field_height(mosaic.mirror, low_end[:, :2]) >= 0.5 * mosaic.receiver.diameter_m)

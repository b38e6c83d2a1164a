"""pose.sensitivity: the measured pose's error for cameras off their calibration, against the solve itself."""

import numpy as np
import pytest

from cabletrack.camera import cameras_from_plant
from cabletrack.geometry import rvec_from_R
from cabletrack.optics import day_trajectory
from cabletrack.pose import LedLayout, estimate_pose
from cabletrack.pose.sensitivity import camera_pose_errors, camera_sensitivity
from cabletrack.sim.identification import true_camera_errors
from cabletrack.sim.observations import simulate_observations
from cabletrack.sim.twin import TruePlant, TwinErrors


def test_first_order_error_is_the_solves(mosaic):
    """Cameras off by the twin's errors (0.1 mrad, 3 mm per axis; seed 3), noise-free blobs through the
    true cameras, solved with the calibrated ones: the pose's error (up to 6 mrad and 3 mm on June 21)
    is the sensitivity times the cameras' errors to 1 % of its size at every pose (second order)."""
    true = TruePlant(mosaic, TwinErrors(), np.random.default_rng(3))
    cal = cameras_from_plant(mosaic)
    real = [c.with_pose(T) for c, T in zip(cal, true.camera_T_C_W)]
    layout = LedLayout.from_plant(mosaic)
    d = true_camera_errors(true)
    _, a = day_trajectory(mosaic, "2026-06-21", "90min")
    S = camera_sensitivity(cal, layout, a.T_W_R)
    assert S.shape == (len(a.T_W_R), 6, 6 * len(cal))
    worst = 0.0
    for T, Sk in zip(a.T_W_R, S):
        obs = simulate_observations(real, layout, T, np.random.default_rng(0), noise_px=0.0, spurious=0)
        res, _ = estimate_pose(cal, mosaic.led_positions_m, obs, prior=T, layout=layout)
        assert res.valid
        e = np.concatenate([rvec_from_R(res.T_W_R[:3, :3] @ T[:3, :3].T), res.T_W_R[:3, 3] - T[:3, 3]])
        pred = Sk @ d
        assert np.linalg.norm(e) > 1e-4  # a real error: the check would pass with nothing otherwise
        assert np.abs(pred - e).max() < 0.01 * np.abs(e).max() + 1e-7, (pred, e)
        worst = max(worst, np.abs(e[:3]).max())
    assert worst > 1e-3  # the orientation errs by milliradians somewhere in the day


def test_a_camera_that_sees_nothing_has_no_effect(mosaic):
    """A camera's columns are zero exactly where it sees no LED (June 21 every hour: both cases occur)."""
    cal = cameras_from_plant(mosaic)
    layout = LedLayout.from_plant(mosaic)
    _, a = day_trajectory(mosaic, "2026-06-21", "1h")
    from cabletrack.pose import visible_leds

    S = camera_sensitivity(cal, layout, a.T_W_R)
    blind = []
    for T, Sk in zip(a.T_W_R, S):
        _, vis = visible_leds(cal, layout, T)
        for c in range(len(cal)):
            blind.append(not vis[c].any())
            assert (np.abs(Sk[:, 6 * c:6 * c + 6]).max() == 0) == blind[-1]
    assert 0 < sum(blind) < len(blind)


def test_pose_errors_model(mosaic):
    """camera_pose_errors: six named parameters per camera with the prior given; poses whose
    sensitivity is not finite are refused with a message that says what to do."""
    _, a = day_trajectory(mosaic, "2026-06-21", "3h")
    e = camera_pose_errors(mosaic, a.T_W_R, rotation_rad=2e-4, position_m=5e-3)
    assert len(e.names) == 6 * len(mosaic.cameras) and e.names[3] == f"cam_x[{mosaic.cameras[0].name}]"
    assert np.allclose(e.sigma[:6], [2e-4] * 3 + [5e-3] * 3)
    far = a.T_W_R[:1].copy()
    far[0, :3, 3] += [0, 0, 500.0]  # far above every camera's view
    with pytest.raises(ValueError, match="fewer than 3 LEDs"):
        camera_pose_errors(mosaic, far)

"""The twin's pose sensor (fast mode): accuracy against the truth, faults."""

import numpy as np
import pytest

from cabletrack.optics.aim import pose_from_center_axis
from cabletrack.sim.sensor import PoseSensor
from cabletrack.sim.twin import TruePlant, TwinErrors


@pytest.fixture(scope="module")
def setup(mosaic):
    twin = TruePlant(mosaic, TwinErrors(), np.random.default_rng(0))
    T = pose_from_center_axis([-3.0, -1.0, 10.0], [0.3, 0.1, 0.95])
    return twin, T


def test_fast_measurement_is_within_the_requirement(mosaic, setup):
    twin, T = setup
    sensor = PoseSensor(mosaic, twin.camera_T_C_W, np.random.default_rng(1))
    prior = T.copy()
    prior[:3, 3] += [0.02, -0.01, 0.01]
    errs = []
    for _ in range(10):
        m, info = sensor.measure(T, prior)
        assert m.valid, m.reason
        errs.append(np.linalg.norm(m.T_W_R[:3, 3] - T[:3, 3]))
    assert np.max(errs) < mosaic.controller.measurement_tolerance_m
    assert m.sigma_position_m < mosaic.controller.max_measurement_sigma_m


def test_all_cameras_lost_gives_an_invalid_pose(mosaic, setup):
    twin, T = setup
    sensor = PoseSensor(mosaic, twin.camera_T_C_W, np.random.default_rng(2))
    m, _ = sensor.measure(T, T, lost_cameras={c.name for c in mosaic.cameras})
    assert not m.valid and m.reason


def test_bad_burst_moves_the_pose_by_the_offset(mosaic, setup):
    twin, T = setup
    a = PoseSensor(mosaic, twin.camera_T_C_W, np.random.default_rng(3))
    m, info = a.measure(T, T, bad_offset_m=0.5)
    assert info["bad"]
    assert 0.49 < np.linalg.norm(m.T_W_R[:3, 3] - T[:3, 3]) < 0.51


def test_unknown_mode_raises(mosaic, setup):
    with pytest.raises(ValueError, match="mode"):
        PoseSensor(mosaic, setup[0].camera_T_C_W, np.random.default_rng(0), mode="video")

"""Fixtures of the pose tests: the mosaic-30m cameras and LED layout, and a few true poses."""

import numpy as np
import pytest

from cabletrack.camera import cameras_from_plant
from cabletrack.geometry.transforms import T_from_Rt, rotation_between
from cabletrack.pose import LedLayout


@pytest.fixture(scope="session")
def cams(mosaic):
    return cameras_from_plant(mosaic)


@pytest.fixture(scope="session")
def layout(mosaic):
    return LedLayout.from_plant(mosaic)


def aim_pose(position, axis):
    """A receiver pose at ``position`` [m] with +z_R along ``axis``, spin the smallest rotation."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    return T_from_Rt(rotation_between(np.array([0.0, 0.0, 1.0]), a), np.asarray(position, float))


@pytest.fixture(scope="session")
def pose_typical():
    return aim_pose([1.0, -4.0, 9.0], [0.3, -0.5, 0.8])

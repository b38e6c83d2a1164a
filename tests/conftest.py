"""Shared fixtures: the built-in plants, mosaic-30m's cameras, LED layout and a typical receiver pose,
the shared data folder."""

from pathlib import Path

import numpy as np
import pytest

from cabletrack.camera import cameras_from_plant
from cabletrack.geometry.transforms import T_from_Rt, rotation_between
from cabletrack.plant import load_plant
from cabletrack.pose import LedLayout

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def mosaic():
    return load_plant("mosaic-30m")


@pytest.fixture(scope="session")
def lab():
    return load_plant("lab-1to15")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recorded data not available: {SHARED_DATA} is absent (it lives in ../shared/data)")
    return SHARED_DATA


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

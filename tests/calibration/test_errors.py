"""One calibration error type: the intrinsic solve and the network calibration raise the same class."""

import numpy as np
import pytest

import cabletrack.calibration.intrinsic as intrinsic
import cabletrack.calibration.network as network
from cabletrack.calibration.errors import CalibrationError
from cabletrack.calibration.synthetic import ring_rig


def test_one_class_importable_from_each_module():
    assert intrinsic.CalibrationError is CalibrationError
    assert network.CalibrationError is CalibrationError
    assert issubclass(CalibrationError, ValueError)
    assert CalibrationError("x").unplaced == [] and CalibrationError("x", ("cam2",)).unplaced == ["cam2"]


def test_intrinsic_error_is_the_one_type():
    board = intrinsic.Board("chessboard", 9, 6, 0.025)
    with pytest.raises(CalibrationError, match="too few good views"):
        intrinsic.calibrate_intrinsics([], board, "pinhole", (640, 480))


def test_network_error_is_the_one_type():
    o = ring_rig(n_cameras=3, n_points=60, seed=1).obs
    k = np.flatnonzero(o.cam == 2)  # camera 2 sees points of its own only: it cannot be placed
    o.point[k] = o.n_points + np.arange(len(k))
    o.point_frame = np.concatenate([o.point_frame, 10_000 + np.arange(len(k))])
    o.point_id = np.concatenate([o.point_id, np.zeros(len(k), int)])
    with pytest.raises(CalibrationError, match="cam2") as err:
        network.calibrate_network(o)
    assert err.value.unplaced == ["cam2"]

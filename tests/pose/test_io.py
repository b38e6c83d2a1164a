"""Tests of cabletrack.pose.io: the pose result file round-trips, and bad files fail clearly (the
target and observations files: tests/exchange)."""

import json

import numpy as np
import pytest

from cabletrack.pose import PoseResult
from cabletrack.pose.io import pose_from_json, read_pose, write_pose_result


def test_pose_result_json_and_no_overwrite(tmp_path, pose_typical):
    res = PoseResult.invalid("", 0, pose_typical)
    res.valid, res.covariance = True, np.eye(6) * 1e-6
    p = tmp_path / "pose.json"
    write_pose_result(p, res)
    doc = json.loads(p.read_text())
    assert set(doc) == {"valid", "position_m", "quaternion_xyzw", "rotation_matrix", "covariance", "cameras_used",
                        "leds_used", "rms_px"}
    np.testing.assert_allclose(read_pose(p), pose_typical, atol=1e-12)
    np.testing.assert_allclose(pose_from_json({"position_m": doc["position_m"], "quaternion_xyzw": doc["quaternion_xyzw"]}),
                               pose_typical, atol=1e-12)
    bad = PoseResult.invalid("too few LEDs: empty frame")
    with pytest.raises(ValueError, match="not overwriting"):
        write_pose_result(p, bad)
    assert json.loads(p.read_text())["valid"] is True
    q = tmp_path / "bad.json"
    write_pose_result(q, bad)
    assert json.loads(q.read_text()) ["reason"] == "too few LEDs: empty frame"
    with pytest.raises(ValueError, match="position_m"):
        pose_from_json({"quaternion_xyzw": [0, 0, 0, 1]})

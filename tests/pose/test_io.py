"""Tests of cabletrack.pose.io: the files of DESIGN.md round-trip, and bad files fail clearly."""

import json

import numpy as np
import pytest

from cabletrack.pose import PoseResult
from cabletrack.sim.observations import simulate_observations
from cabletrack.pose.io import (observations_from_json, observations_to_json, pose_from_json, read_observations,
                                read_pose, read_targets_csv, write_observations, write_pose_result, write_targets_csv)


def test_targets_csv_round_trip(tmp_path, layout):
    p = tmp_path / "leds.csv"
    write_targets_csv(p, layout.ids, layout.positions_m)
    assert p.read_text().splitlines()[0] == "id,x_m,y_m,z_m"
    ids, pos = read_targets_csv(p)
    np.testing.assert_array_equal(ids, layout.ids)
    np.testing.assert_allclose(pos, layout.positions_m, atol=1e-6)


def test_targets_csv_errors(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("id,x,y,z\n0,1,2,3\n")
    with pytest.raises(ValueError, match="header"):
        read_targets_csv(p)
    p.write_text("id,x_m,y_m,z_m\n0,1,two,3\n")
    with pytest.raises(ValueError, match="line 2"):
        read_targets_csv(p)


def test_observations_round_trip_json_and_jsonl(tmp_path, cams, layout, pose_typical):
    rng = np.random.default_rng(31)
    frames = [simulate_observations(cams, layout, pose_typical, rng, noise_px=0.2, spurious=1.0, time=t)
              for t in ("2026-06-21T10:00:00+00:00", None)]
    for name, fr in (("one.json", frames[:1]), ("many.jsonl", frames)):
        p = tmp_path / name
        write_observations(p, fr)
        back = read_observations(p)
        assert len(back) == len(fr)
        for a, b in zip(fr, back):
            assert a.time == b.time and set(a.uv) == set(b.uv)
            for n in a.uv:
                np.testing.assert_allclose(b.uv[n], a.uv[n], atol=1e-4)
                np.testing.assert_allclose(b.sigma_px[n], a.sigma_px[n])
    doc = json.loads((tmp_path / "one.json").read_text())
    assert set(doc) == {"time", "cameras"} and len(next(iter(doc["cameras"].values()))[0]) == 3


def test_observations_with_ids_and_errors():
    obs = observations_from_json({"time": None, "cameras": {"a": [[1, 2], [3, 4, 0.5], [5, 6, None, 7]]}},
                                 id_to_index={7: 2})
    np.testing.assert_array_equal(obs.ids["a"], [-1, -1, 2])
    assert np.isnan(obs.sigma_px["a"][0]) and obs.sigma_px["a"][1] == 0.5
    with pytest.raises(ValueError, match="cameras"):
        observations_from_json({"time": None})
    with pytest.raises(ValueError, match="blob 0"):
        observations_from_json({"cameras": {"a": [[1]]}})
    with pytest.raises(ValueError, match="numbers"):
        observations_from_json({"cameras": {"a": [["x", 2]]}})
    # an id not in the layout maps to -2, which the estimator rejects as "unknown LED id"
    assert observations_from_json({"cameras": {"a": [[1, 2, None, 99]]}}, id_to_index={7: 2}).ids["a"][0] == -2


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

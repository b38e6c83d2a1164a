"""ObservationSet: built from frames and back (JSON Lines round trip, files written by main's writer
read the same), string ids, MultiCamSelfCal import (real data), .rad files, merging."""

import json
from pathlib import Path

import numpy as np
import pytest

from cabletrack.calibration.observations import ObservationSet, read_mcsc, read_observation_set, read_rad
from cabletrack.exchange.observations import Observations, write_observations

DATA = Path(__file__).resolve().parents[1] / "data" / "exchange"


def _obs():
    # 3 frames, 2 cameras, LED ids 0/1, one static target id 9 seen in every frame
    rows = []
    rng = np.random.default_rng(1)
    for f in range(3):
        for c in range(2):
            for i in (0, 1, 9):
                rows.append((f, c, i, *rng.uniform(0, 500, 2), 0.3))
    from cabletrack.calibration.observations import _from_records

    return _from_records(["a", "b"], [[640, 480], [640, 480]], rows, ["2026-06-21T10:00:00Z", None, None], {9},
                         {"format": "test"})


def test_jsonl_round_trip(tmp_path):
    o = _obs()
    assert o.n_points == 3 * 2 + 1  # (frame, id) for the LEDs, one point for the static target
    assert o.point_id.tolist() == ["9", "0", "1", "0", "1", "0", "1"]  # static first, then (frame, id)
    p = tmp_path / "o.jsonl"
    write_observations(p, o.to_frames())
    back = read_observation_set(p, static_ids={"9"})
    assert back.camera_names == o.camera_names
    assert back.n_obs == o.n_obs and back.n_points == o.n_points
    # same observations (order-independent): sort by (point key, cam)
    def key(x):
        k = np.stack([x.point_frame[x.point], x.point_id[x.point], x.cam], 1)
        return np.lexsort(k.T[::-1])
    a, b = key(o), key(back)
    np.testing.assert_allclose(back.uv[b], o.uv[a], atol=1e-9)
    np.testing.assert_allclose(back.sigma_px[b], o.sigma_px[a])
    assert back.times[0] == "2026-06-21T10:00:00Z"


def test_jsonl_without_ids(tmp_path):
    p = tmp_path / "wand.jsonl"
    lines = [{"time": None, "cameras": {"a": [[1.0, 2.0]], "b": [[3.0, 4.0]]}},
             {"time": None, "cameras": {"a": [[5.0, 6.0], [7.0, 8.0]], "b": [[9.0, 10.0]]}}]
    p.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    o = read_observation_set(p)
    # frame 0: one point seen by both; frame 1: camera a has two id-less blobs -> skipped
    assert o.source["skipped_blobs"] == 2
    assert o.n_obs == 3
    assert o.views_per_point().tolist() == [2, 1]


def test_jsonl_errors(tmp_path):
    p = tmp_path / "bad.jsonl"
    p.write_text('{"time": null, "cameras": {"a": [[1.0]]}}\n')
    with pytest.raises(ValueError, match="blob"):
        read_observation_set(p)
    p.write_text("not json\n")
    with pytest.raises(ValueError, match="bad.jsonl, line 1: not JSON"):
        read_observation_set(p)
    with pytest.raises(ValueError, match="format"):
        read_observation_set(p, format="csv")
    p.write_text('{"time": null, "cameras": {"z": [[1, 2]]}}\n')
    with pytest.raises(ValueError, match="unknown camera 'z'"):
        read_observation_set(p, camera_names=["a"])


def test_file_written_by_main_reads_the_same():
    """recording_main.jsonl: written by main's calibration.observations.write_jsonl (integer ids,
    static target 9); expected: what main's read_jsonl(static_ids={9}) read, ids as strings."""
    exp = json.loads((DATA / "recording_main.expected.json").read_text())
    for static in ({9}, {"9"}):
        o = read_observation_set(DATA / "recording_main.jsonl", static_ids=static)
        assert o.camera_names == exp["camera_names"] and o.times == exp["times"]
        for k in ("cam", "point", "uv", "sigma_px", "point_frame"):
            np.testing.assert_array_equal(getattr(o, k), exp[k], err_msg=k)
        assert o.point_id.tolist() == exp["point_id"]


def test_named_ids_and_mixed_frames():
    """Named targets and LEDs: points keyed by (frame, id) with names; static names are one point;
    numeric ids sort by value (10 after 9)."""
    f0 = Observations(uv={"a": np.array([[1.0, 2], [3, 4], [5, 6]]), "b": np.array([[7.0, 8], [9, 10]])},
                      ids={"a": np.array(["T01", "10", "9"]), "b": np.array(["T01", "9"])})
    f1 = Observations(uv={"b": np.array([[11.0, 12], [13, 14]])}, ids={"b": np.array(["T01", "led7"])})
    o = ObservationSet.from_frames([f0, f1], static_ids=["T01"])
    assert o.point_id.tolist() == ["T01", "9", "10", "led7"] and o.point_frame.tolist() == [-1, 0, 0, 1]
    assert o.static_point("T01") == 0 and o.static_point("9") == -1
    assert o.views_per_point().tolist() == [2, 2, 1, 1]
    back = ObservationSet.from_frames(o.to_frames(), static_ids=["T01"])
    np.testing.assert_array_equal(back.point_id, o.point_id)
    assert back.n_obs == o.n_obs


def test_mcsc_import_real_data(shared_data):
    folder = shared_data / "led-wand-4cam"
    o = read_mcsc(folder)
    assert o.camera_names == [l.strip() for l in (folder / "camera_order.txt").read_text().splitlines() if l.strip()]
    idm = np.loadtxt(folder / "IdMat.dat")
    pts = np.loadtxt(folder / "points.dat")
    assert o.n_obs == int(idm.sum())  # every seen entry, and nothing else
    assert o.n_points == idm.shape[1]  # one LED per frame
    np.testing.assert_array_equal(o.image_size, np.loadtxt(folder / "Res.dat").astype(int))
    # one observation checked against the raw file: camera 2, first frame it sees
    f = int(np.flatnonzero(idm[2] > 0)[0])
    k = np.flatnonzero((o.cam == 2) & (o.point_frame[o.point] == f))[0]
    np.testing.assert_allclose(o.uv[k], pts[6:8, f])
    assert o.source["use_nth_frame"] == "2"


def test_rad_file(tmp_path):
    K = np.array([[1000.5, 0.0, 320.25], [0.0, 1001.0, 240.75], [0.0, 0.0, 1.0]])
    kc = [-0.2, 0.05, 0.001, -0.002]
    lines = [f"K{i + 1}{j + 1} = {K[i, j]}" for i in range(3) for j in range(3)] + [""]
    lines += [f"kc{i + 1} = {v}" for i, v in enumerate(kc)]
    (tmp_path / "cam1.rad").write_text("\n".join(lines) + "\n")
    it = read_rad(tmp_path / "cam1.rad")
    np.testing.assert_allclose(it.K, K)
    np.testing.assert_allclose(it.dist[:4], kc)  # Caltech kc1..kc4 = OpenCV k1 k2 p1 p2
    (tmp_path / "cam2.rad").write_text("K11 = 1\n")
    with pytest.raises(ValueError, match="missing"):
        read_rad(tmp_path / "cam2.rad")


def test_merge_repeated_is_weighted_mean():
    o = _obs()
    m = o.merge_repeated()
    # the static target: 3 sightings per camera -> 1, with sigma / sqrt(3) and the mean position
    tp = o.static_point(9)
    for c in range(2):
        rows = np.flatnonzero((o.point == tp) & (o.cam == c))
        k = np.flatnonzero((m.point == tp) & (m.cam == c))
        assert len(rows) == 3 and len(k) == 1
    # the sightings here are spread over hundreds of px: all but the median one are rejected at 2 px
    o2 = ObservationSet(o.camera_names, o.image_size, [0, 0, 0, 1], [0, 0, 0, 0],
                        [[10, 20], [10.3, 20.1], [9.9, 19.8], [5, 5]], [0.2, 0.2, 0.2, 0.2], [-1], ["9"])
    m2 = o2.merge_repeated()
    assert m2.n_obs == 2
    k = int(np.flatnonzero(m2.cam == 0)[0])
    np.testing.assert_allclose(m2.uv[k], [(10 + 10.3 + 9.9) / 3, (20 + 20.1 + 19.8) / 3])
    np.testing.assert_allclose(m2.sigma_px[k], 0.2 / np.sqrt(3))


def test_bad_indices():
    with pytest.raises(ValueError, match="camera index"):
        ObservationSet(["a"], [[10, 10]], [1], [0], [[1, 2]], [1.0], [0], ["0"])


def test_integer_point_ids_read_as_strings():
    o = ObservationSet(["a"], [[10, 10]], [0, 0], [0, 1], [[1, 2], [3, 4]], [1.0, 1.0], [0, 0], [7, -1])
    assert o.point_id.tolist() == ["7", ""]

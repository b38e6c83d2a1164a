"""Tests of cabletrack.exchange.observations: frames round-trip through JSON and JSON Lines, ids are
strings, files written by earlier writers read as they did, malformed files fail naming the problem."""

import json
from pathlib import Path

import numpy as np
import pytest

from cabletrack.exchange.observations import (NO_ID, Observations, observations_from_json, observations_to_json,
                                              read_observations, write_observations)

DATA = Path(__file__).resolve().parents[1] / "data" / "exchange"


def _frames(seed=11):
    rng = np.random.default_rng(seed)
    a = Observations(uv={"cam-a": rng.uniform(0, 2000, (5, 2)), "cam-b": rng.uniform(0, 2000, (3, 2))},
                     sigma_px={"cam-a": np.array([0.2, np.nan, 0.5, 1.0, 0.3]), "cam-b": np.full(3, np.nan)},
                     ids={"cam-a": np.array(["T01", NO_ID, "led7", "3", NO_ID])}, time="2026-06-21T10:00:00+00:00")
    b = Observations(uv={"cam-a": np.zeros((0, 2))}, sigma_px={"cam-a": np.zeros(0)})
    return [a, b]


def _assert_same(a, b, atol=0.0):
    assert a.time == b.time and list(a.uv) == list(b.uv)
    for n in a.uv:
        np.testing.assert_allclose(b.uv[n], a.uv[n], atol=atol, rtol=0)
        np.testing.assert_allclose(b.sigma_px[n], a.sigma_px[n], atol=atol, rtol=0)
    assert {n: v.tolist() for n, v in a.ids.items()} == {n: v.tolist() for n, v in b.ids.items()}


@pytest.mark.parametrize("name, n", [("one.json", 1), ("many.jsonl", 2), ("one.jsonl", 1)])
def test_round_trip_exact(tmp_path, name, n):
    frames = _frames()[:n]
    p = tmp_path / name
    write_observations(p, frames)
    text = p.read_text()
    assert text.count("\n") == n and (name.endswith(".json") or all(json.loads(l) for l in text.splitlines()))
    back = read_observations(p)
    assert len(back) == n
    for a, b in zip(frames, back):
        _assert_same(a, b)  # exact: the shortest text of a float reads back to the same float


def test_round_trip_rounded(tmp_path):
    p = tmp_path / "r.jsonl"
    write_observations(p, _frames(), decimals=4)
    for a, b in zip(_frames(), read_observations(p)):
        _assert_same(a, b, atol=5e-5)


def test_blob_forms_and_integer_ids():
    doc = {"time": None, "cameras": {"a": [[1, 2], [3, 4, 0.5], [5, 6, None, 7], [7, 8, 0.1, "T01"],
                                           [None, 9, None, None], [1, 1, 1, " 007"]]}}
    o = observations_from_json(doc)
    np.testing.assert_array_equal(o.uv["a"][:4], [[1, 2], [3, 4], [5, 6], [7, 8]])
    assert np.isnan(o.uv["a"][4, 0]) and o.uv["a"][4, 1] == 9
    np.testing.assert_array_equal(o.sigma_px["a"], [np.nan, 0.5, np.nan, 0.1, np.nan, 1])
    assert o.ids["a"].tolist() == [NO_ID, NO_ID, "7", "T01", NO_ID, "7"]
    assert observations_from_json({"cameras": {"a": [[1, 2]]}}).ids == {}  # no ids: no entry
    back = observations_to_json(o)["cameras"]["a"]
    assert [r[3] for r in back] == [None, None, "7", "T01", None, "7"] and back[0][2] is None


def test_files_written_by_earlier_writers_read_the_same():
    """frames_main.jsonl: written by main's pose.io.write_observations (4 decimals, integer ids,
    spurious blobs with a null id); the expected values are what main's pose.io.read_observations
    read (ids mapped back to the layout's ids)."""
    frames = read_observations(DATA / "frames_main.jsonl")
    exp = json.loads((DATA / "frames_main.expected.json").read_text())
    assert len(frames) == len(exp) == 2
    for f, e in zip(frames, exp):
        assert f.time == e["time"] and list(f.uv) == list(e["uv"])
        for n in f.uv:
            np.testing.assert_array_equal(f.uv[n], e["uv"][n])
            np.testing.assert_array_equal(f.sigma_px[n], np.array(e["sigma_px"][n], float))
            assert f.ids[n].tolist() == [NO_ID if i is None else i for i in e["ids"][n]]
    rec = read_observations(DATA / "recording_main.jsonl")  # main's calibration.observations.write_jsonl
    raw = [json.loads(l) for l in (DATA / "recording_main.jsonl").read_text().splitlines()]
    assert [f.time for f in rec] == [r["time"] for r in raw]
    for f, r in zip(rec, raw):
        for n, blobs in r["cameras"].items():
            np.testing.assert_array_equal(f.uv[n], [b[:2] for b in blobs])
            assert f.ids[n].tolist() == [str(b[3]) for b in blobs]


@pytest.mark.parametrize("doc, match", [
    ([1, 2], r"expected an object with a 'cameras' map"),
    ({"time": None}, r"expected an object with a 'cameras' map"),
    ({"time": 5, "cameras": {}}, r"'time' must be an ISO-8601 string or null, got 5"),
    ({"cameras": {"a": {"x": 1}}}, r"camera 'a': expected a list of blobs"),
    ({"cameras": {"a": [[1]]}}, r"camera 'a', blob 0: expected \[x, y\], \[x, y, sigma_px\] or \[x, y, sigma_px, id\]"),
    ({"cameras": {"a": [[1, 2], [1, 2, 3, 4, 5]]}}, r"camera 'a', blob 1: expected \[x, y\]"),
    ({"cameras": {"a": [["x", 2]]}}, r"blob 0: x must be a number or null, got 'x'"),
    ({"cameras": {"a": [[1, True]]}}, r"blob 0: y must be a number or null, got True"),
    ({"cameras": {"a": [[1, 2, -0.5]]}}, r"blob 0: sigma_px must be positive or null, got -0.5"),
    ({"cameras": {"a": [[1, 2, 0.5, 7.5]]}}, r"blob 0: id: an id must be a string or an integer, got 7.5"),
    ({"cameras": {"a": [[1, 2, 0.5, ""]]}}, r"blob 0: id: the id is empty"),
])
def test_malformed_frames(doc, match):
    with pytest.raises(ValueError, match=match):
        observations_from_json(doc, where="f.jsonl, line 3")
    with pytest.raises(ValueError, match=r"^f.jsonl, line 3: "):
        observations_from_json(doc, where="f.jsonl, line 3")


def test_malformed_files_name_the_line(tmp_path):
    p = tmp_path / "bad.jsonl"
    p.write_text('{"time": null, "cameras": {}}\n\nnot json\n')
    with pytest.raises(ValueError, match=r"bad.jsonl, line 3: not JSON"):
        read_observations(p)
    p.write_text('{"time": null, "cameras": {}}\n{"time": null, "cameras": {"a": [[1]]}}\n')
    with pytest.raises(ValueError, match=r"bad.jsonl, line 2: camera 'a', blob 0"):
        read_observations(p)
    p.write_text("")
    assert read_observations(p) == []

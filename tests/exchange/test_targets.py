"""Tests of cabletrack.exchange.targets: the target layout CSV round-trips, ids are strings,
files written by earlier writers read as they did, and each malformed file fails naming the problem."""

import json
from pathlib import Path

import numpy as np
import pytest

from cabletrack.exchange.targets import read_targets, target_id, write_targets

DATA = Path(__file__).resolve().parents[1] / "data" / "exchange"


def test_target_id_canonical_strings():
    assert target_id(7) == target_id("7") == target_id(" 007 ") == target_id("+7") == target_id(np.int64(7)) == "7"
    assert target_id(7.0) == "7" and target_id(-3) == "-3"
    assert target_id(" T01 ") == "T01" and target_id("led7") == "led7" and target_id("T1") != target_id("T01")
    for bad in ("", "  ", True, 7.5, float("nan"), None, [1]):
        with pytest.raises(ValueError, match="id"):
            target_id(bad)


def test_round_trip_named_ids_and_sigma(tmp_path):
    rng = np.random.default_rng(3)
    ids = ["T01", "T02", "led7", "12"]
    P = rng.uniform(-20, 20, (4, 3))
    S = np.array([0.0002, np.nan, 0.001, 1e-5])
    p = tmp_path / "t.csv"
    write_targets(p, ids, P, S)
    assert p.read_text().splitlines()[0] == "id,x_m,y_m,z_m,sigma_m"
    t = read_targets(p)
    assert t.ids.tolist() == ids and t.index() == {"T01": 0, "T02": 1, "led7": 2, "12": 3}
    np.testing.assert_allclose(t.positions_m, P, atol=5e-7)  # written to the micrometre
    np.testing.assert_allclose(t.sigma_m, S)
    ref = t.by_id(default_sigma_m=0.003)
    assert ref["T02"][1] == 0.003 and ref["T01"][1] == 0.0002
    np.testing.assert_allclose(ref["led7"][0], P[2], atol=5e-7)
    write_targets(p, [0, 1, 2], P[:3])  # integer ids, no sigma column
    assert p.read_text().splitlines()[0] == "id,x_m,y_m,z_m"
    t = read_targets(p)
    assert t.ids.tolist() == ["0", "1", "2"] and np.all(np.isnan(t.sigma_m))


def test_files_written_by_earlier_writers_read_the_same():
    """leds_main.csv: written by main's pose.io.write_targets_csv (integer ids, CRLF);
    reference_main.csv read by main's calibration.datum.read_reference_targets (sigma_m column,
    one empty sigma, a zero-padded integer id). The expected values are what main's readers read."""
    exp = json.loads((DATA / "targets_main.expected.json").read_text())
    t = read_targets(DATA / "leds_main.csv")
    assert t.ids.tolist() == exp["leds"]["ids"]
    np.testing.assert_array_equal(t.positions_m, exp["leds"]["positions_m"])
    ref = read_targets(DATA / "reference_main.csv").by_id(default_sigma_m=0.001)
    assert sorted(ref) == sorted(exp["reference"])
    for k, (xyz, sig) in exp["reference"].items():
        np.testing.assert_array_equal(ref[k][0], xyz)
        assert ref[k][1] == sig


@pytest.mark.parametrize("text, match", [
    ("", r"line 1: the header must start 'id,x_m,y_m,z_m'.*empty file"),
    ("id,x,y,z\n0,1,2,3\n", r"line 1: the header must start 'id,x_m,y_m,z_m'.*got 'id,x,y,z'"),
    ("id,x_m,y_m,z_m\n0,1,two,3\n", r"line 2: y_m must be a number, got 'two'"),
    ("id,x_m,y_m,z_m\n0,1,2,3\n\n1,1,2,inf\n", r"line 4: z_m must be finite, got 'inf'"),
    ("id,x_m,y_m,z_m\n0,1,2\n", r"line 2: expected 4 values \(id,x_m,y_m,z_m\), got 3"),
    ("id,x_m,y_m,z_m\nT1,1,2,3\nT2,1,2,3\nT1,4,5,6\n", r"line 4: duplicate id 'T1' \(first on line 2\)"),
    ("id,x_m,y_m,z_m\n7,1,2,3\n007,1,2,3\n", r"line 3: duplicate id '7'"),
    ("id,x_m,y_m,z_m\n ,1,2,3\n", r"line 2: id: the id is empty"),
    ("id,x_m,y_m,z_m,sigma_m\nA,1,2,3,-0.1\n", r"line 2: sigma_m must be positive, got '-0.1'"),
    ("id,x_m,y_m,z_m,sigma_m\nA,1,2,3,x\n", r"line 2: sigma_m must be a number, got 'x'"),
])
def test_malformed_files(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=match) as err:
        read_targets(p)
    assert str(p) in str(err.value)


def test_writer_refuses_what_the_reader_would(tmp_path):
    with pytest.raises(ValueError, match="unique"):
        write_targets(tmp_path / "t.csv", ["7", 7], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        write_targets(tmp_path / "t.csv", ["a"], [[0, np.nan, 0]])
    with pytest.raises(ValueError, match="2 ids for 1 positions"):
        write_targets(tmp_path / "t.csv", ["a", "b"], [[0, 0, 0]])

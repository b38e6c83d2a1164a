"""The provenance record: versions, command line, UTC time, inputs with their SHA-256."""

import datetime as dt
import hashlib
import json
import shlex

import numpy as np
import scipy

import cabletrack
from cabletrack.exchange.provenance import command_line, describe_inputs, provenance, sha256_file, versions


def test_versions_are_the_running_ones():
    v = versions()
    assert v["numpy"] == np.__version__ and v["scipy"] == scipy.__version__
    assert v["cabletrack"] == cabletrack.__version__
    assert set(v) >= {"python", "cabletrack", "numpy", "scipy", "opencv", "pandas", "pvlib", "matplotlib"}


def test_sha256_matches_hashlib(tmp_path):
    data = np.random.default_rng(0).bytes(3 << 20)  # more than one read chunk
    p = tmp_path / "a.bin"
    p.write_bytes(data)
    assert sha256_file(p) == hashlib.sha256(data).hexdigest()


def test_inputs_files_folders_names_missing(tmp_path):
    f = tmp_path / "targets.csv"
    f.write_text("id,x_m,y_m,z_m\n")
    recs = describe_inputs([f, tmp_path, "mosaic-30m", tmp_path / "gone.yaml", None, ""])
    assert recs[0] == {"path": str(f), "sha256": hashlib.sha256(f.read_bytes()).hexdigest(), "bytes": 15}
    assert recs[1] == {"path": str(tmp_path), "kind": "folder"}
    assert recs[2] == {"name": "mosaic-30m"}
    assert recs[3] == {"path": str(tmp_path / "gone.yaml"), "kind": "missing"}
    assert len(recs) == 4


def test_command_line_round_trips_through_the_shell():
    argv = ["/usr/bin/cabletrack", "calib", "intrinsic", "a b.png", "--model", "fisheye"]
    line = command_line(argv)
    assert line.startswith("cabletrack ") and shlex.split(line)[1:] == argv[1:]


def test_record_is_json_and_in_utc(tmp_path):
    t = dt.datetime(2026, 6, 21, 14, 0, 5, 123, tzinfo=dt.timezone(dt.timedelta(hours=2)))
    rec = provenance(command="cabletrack x", settings={"seed": 3}, inputs=[], created_utc=t)
    assert rec["created_utc"] == "2026-06-21T12:00:05+00:00"
    assert rec["command"] == "cabletrack x" and rec["settings"] == {"seed": 3} and rec["inputs"] == []
    assert json.loads(json.dumps(rec)) == rec
    now = dt.datetime.fromisoformat(provenance()["created_utc"])
    assert abs((now - dt.datetime.now(dt.timezone.utc)).total_seconds()) < 60

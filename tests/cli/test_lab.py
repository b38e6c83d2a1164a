"""`cabletrack lab run` in-process: the twin's bench end to end (table, CSV, PNG, JSON), the same run
from the recorded folder it writes (a round trip through the documented layout), bad input."""

import csv
import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()
TWIN = ["lab", "run", "--plant", "lab-1to15", "--wand-frames", "30", "--binning", "2", "--step", "240min",
        "--seed", "4"]


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    d = tmp_path_factory.mktemp("lab")
    r = runner.invoke(app, TWIN + ["--out", str(d / "out"), "--write-recording", str(d / "rec"), "--json"])
    assert r.exit_code == 0, r.output
    return d, json.loads(r.stdout)


def test_twin_run_reports_measured_against_set(twin):
    d, res = twin
    assert res["mode"] == "twin" and res["problems"] == []
    assert max(res["camera_centre_error_mm"].values()) < 1.0
    rows = res["settings"]
    assert len(rows) >= 3 and all(r["valid"] for r in rows)
    assert max(r["axis_error_mrad"] for r in rows) < 1.0 and max(r["centre_error_mm"] for r in rows) < 1.0
    assert set(res["survey"]["per_camera"]) == {"ne", "nw", "sw", "se"}
    # the files: the CSV has a row per setting, the PNG is a PNG, result.json is the JSON printed
    with (d / "out" / "poses.csv").open() as fh:
        assert [r["setting"] for r in csv.DictReader(fh)] == [r["setting"] for r in rows]
    assert (d / "out" / "poses.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((d / "out" / "result.json").read_text())["settings"][0]["setting"] == rows[0]["setting"]


def test_recorded_folder_gives_the_same_result(twin):
    d, res = twin
    r = runner.invoke(app, ["lab", "run", "--plant", "lab-1to15", "--recording", str(d / "rec"), "--binning", "2",
                            "--out", str(d / "out-rec")])
    assert r.exit_code == 0, r.output
    assert all(s["setting"] in r.stdout for s in res["settings"])  # the table names every setting
    rec = json.loads((d / "out-rec" / "result.json").read_text())
    assert rec["mode"] == "recorded"
    for a, b in zip(rec["settings"], res["settings"]):  # lossless PNG frames: the same numbers
        assert a["setting"] == b["setting"]
        np.testing.assert_allclose(a["centre_m"], b["centre_m"], atol=1e-9)


def test_bad_recordings(twin, tmp_path):
    d, _ = twin
    r = runner.invoke(app, ["lab", "run", "--recording", str(tmp_path / "none")])
    assert r.exit_code == 2 and "no recording folder" in r.stderr
    rec = tmp_path / "rec"
    shutil.copytree(d / "rec", rec)
    # the survey holds two targets only: the calibration fails with its reason
    lines = (rec / "survey.csv").read_text().splitlines()
    (rec / "survey.csv").write_text("\n".join(lines[:3]) + "\n")
    r = runner.invoke(app, ["lab", "run", "--recording", str(rec), "--binning", "2", "--json"])
    assert r.exit_code == 1
    out = json.loads(r.stdout)
    assert "only 2 surveyed targets" in out["problems"][0] and out["calibration"] is None
    # a camera without wand frames
    shutil.rmtree(rec / "wand" / "se")
    r = runner.invoke(app, ["lab", "run", "--recording", str(rec)])
    assert r.exit_code == 2 and "no frames (*.png) of camera 'se'" in r.stderr

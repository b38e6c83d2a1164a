"""The CLI of the foundation, run in-process through typer's runner."""

import json
import tomllib

import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()


def test_sun_json_matches_the_spa_example():
    r = runner.invoke(app, ["sun", "--lat", "39.742476", "--lon", "-105.1786", "--alt", "1830.14", "--pressure",
                            "82000", "--temperature", "11", "--time", "2003-10-17T12:30:30-07:00", "--json"])
    assert r.exit_code == 0, r.output
    row = json.loads(r.stdout)[0]
    # pvlib's delta T estimate for 2003 differs from the paper's 67 s by under 1 s: < 0.001 deg.
    assert row["zenith_deg"] == pytest.approx(50.11162, abs=1e-3)
    assert row["azimuth_deg"] == pytest.approx(194.34024, abs=1e-3)
    assert row["time"] == "2003-10-17T19:30:30+00:00"
    assert set(row) == {"time", "zenith_deg", "azimuth_deg", "elevation_deg", "sun_vector"}


def test_sun_refuses_naive_time_and_hpa():
    r = runner.invoke(app, ["sun", "--plant", "mosaic-30m", "--time", "2026-06-21T12:00"])
    assert r.exit_code != 0 and "offset" in r.stderr
    r = runner.invoke(app, ["sun", "--lat", "42", "--lon", "0", "--pressure", "1013", "--time", "2026-06-21T12:00Z"])
    assert r.exit_code != 0 and "hPa" in r.stderr


def test_aim_day_json(mosaic):
    r = runner.invoke(app, ["aim", "--plant", "mosaic-30m", "--date", "2026-06-21", "--step", "1h", "--json"])
    assert r.exit_code == 0
    rows = json.loads(r.stdout)
    assert len(rows) == 24
    ok = [x for x in rows if x["trackable"]]
    assert 10 <= len(ok) <= 14 and all(x["reason"] == "" for x in ok)
    assert all(x["reason"] for x in rows if not x["trackable"])
    for key in ("time", "sun_vector", "trackable", "reason", "receiver_center_m", "receiver_axis", "curvature_center_m"):
        assert key in rows[0]


def test_plant_validate_and_export(tmp_path):
    out = tmp_path / "mine.toml"
    r = runner.invoke(app, ["plant", "export", "mosaic-30m", "-o", str(out)])
    assert r.exit_code == 0 and out.exists()
    assert runner.invoke(app, ["plant", "validate", str(out)]).exit_code == 0
    r = runner.invoke(app, ["plant", "export", "mosaic-30m", "-o", str(out)])
    assert r.exit_code != 0 and "--force" in r.stderr  # never overwritten silently
    text = out.read_text().replace("mass_kg = 600.0", "mass_kg = -600.0")
    out.write_text(text)
    r = runner.invoke(app, ["plant", "validate", str(out)])
    assert r.exit_code == 1 and "receiver.mass_kg = -600.0" in r.stderr
    r = runner.invoke(app, ["plant", "validate", str(out), "--json"])
    assert r.exit_code == 1 and json.loads(r.stdout)["valid"] is False
    assert tomllib.loads(runner.invoke(app, ["plant", "export", "lab-1to15"]).stdout)["name"] == "lab-1to15"


def test_plant_show_json():
    r = runner.invoke(app, ["plant", "show", "mosaic-30m", "--json"])
    assert r.exit_code == 0
    s = json.loads(r.stdout)
    assert s["cables"] == 8 and len(s["cameras"]) == 8 and "receiver.mass_kg" in s["assumptions"]


def test_aim_plot_is_written(tmp_path):
    out = tmp_path / "aim.png"
    r = runner.invoke(app, ["aim", "--plant", "mosaic-30m", "--date", "2026-12-21", "--step", "30min", "--plot", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000

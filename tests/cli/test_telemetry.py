"""`cabletrack telemetry summary`: the same figures as the library's summary, as a table and as JSON;
a database of a newer schema or a missing file is a clean error."""

import datetime as dt
import json
import sqlite3

import numpy as np
from typer.testing import CliRunner

from cabletrack.cli.main import app
from cabletrack.runtime.states import Event
from cabletrack.runtime.summary import summarize
from cabletrack.runtime.telemetry import SCHEMA_VERSION, CycleRecord, TelemetryWriter

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()
T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def small_db(path):
    with TelemetryWriter(path, cables=["a", "b"]) as w:
        for k in range(11):
            Tm = np.eye(4)
            Tm[0, 3] = 0.001 * k
            w.write_cycle(CycleRecord(T0 + dt.timedelta(seconds=k), "TRACKING" if k < 8 else "HOLD",
                                      target_T_W_R=np.eye(4), measured_T_W_R=Tm, measured_valid=k < 8,
                                      measured_covariance=np.eye(6) * 1e-6, commands_m=np.ones(2),
                                      latency_s={"pose": 0.01}))
        w.write_event(Event(T0 + dt.timedelta(seconds=8), "transition", "TRACKING", "HOLD", "pose invalid"))
    return path


def test_summary_json_and_table(tmp_path):
    db = small_db(tmp_path / "t.sqlite")
    r = runner.invoke(app, ["telemetry", "summary", str(db), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout) == json.loads(json.dumps(summarize(db)))
    r = runner.invoke(app, ["telemetry", "summary", str(db)])
    assert r.exit_code == 0, r.output
    assert "11 cycles" in r.stdout and "TRACKING -> HOLD x1" in r.stdout
    assert "position deviation p95 [mm]" in r.stdout and "6.6" in r.stdout  # p95 of 0..7 mm


def test_summary_errors(tmp_path):
    db = small_db(tmp_path / "t.sqlite")
    con = sqlite3.connect(db)
    con.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION + 1),))
    con.commit()
    con.close()
    r = runner.invoke(app, ["telemetry", "summary", str(db)])
    err = " ".join(r.stderr.split())  # the console wraps long lines
    assert r.exit_code == 2 and f"schema version {SCHEMA_VERSION + 1}, newer than the version {SCHEMA_VERSION}" in err
    r = runner.invoke(app, ["telemetry", "summary", str(tmp_path / "absent.sqlite")])
    assert r.exit_code == 2 and "no telemetry database" in " ".join(r.stderr.split())


def test_export_csv_and_parquet(tmp_path):
    import pandas as pd

    db = small_db(tmp_path / "t.sqlite")
    out = tmp_path / "out"
    r = runner.invoke(app, ["telemetry", "export", str(db), "--format", "csv", "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    files = json.loads(r.stdout)
    cyc = pd.read_csv(files["cycles"]["path"])
    assert len(cyc) == 11 and {"commands_m.a", "commands_m.b", "latency_s.pose", "measured_covariance.x.x",
                               "measured_covariance.rx.z"} <= set(cyc.columns)
    # round trip against what was written: 1 mm steps in x, the covariance's diagonal, the commands
    np.testing.assert_allclose(cyc["measured_x_m"], 0.001 * np.arange(11))
    np.testing.assert_allclose(cyc["measured_covariance.x.x"], 1e-6)
    np.testing.assert_allclose(cyc["measured_covariance.rx.z"], 0.0)
    np.testing.assert_allclose(cyc[["commands_m.a", "commands_m.b"]], 1.0)
    assert pd.Timestamp(cyc["time_utc"][3]) == pd.Timestamp(T0 + dt.timedelta(seconds=3))
    ev = pd.read_csv(files["events"]["path"])
    assert list(ev["reason"]) == ["pose invalid"]
    r = runner.invoke(app, ["telemetry", "export", str(db), "--format", "parquet", "-o", str(out)])
    assert r.exit_code == 0, r.output
    pq = pd.read_parquet(out / "t.cycles.parquet")
    np.testing.assert_allclose(pq["measured_x_m"], cyc["measured_x_m"])
    assert pq["time_utc"].dt.tz is not None and not list(out.glob(".*tmp*"))  # atomic: no temporaries left


def test_export_errors(tmp_path):
    db = small_db(tmp_path / "t.sqlite")
    r = runner.invoke(app, ["telemetry", "export", str(db), "--format", "xlsx"])
    assert r.exit_code == 2 and "expected one of csv, parquet" in " ".join(r.stderr.split())
    r = runner.invoke(app, ["telemetry", "export", str(tmp_path / "absent.sqlite")])
    assert r.exit_code == 2 and "no telemetry database" in " ".join(r.stderr.split())
    (tmp_path / "file").write_text("x")
    r = runner.invoke(app, ["telemetry", "export", str(db), "-o", str(tmp_path / "file")])
    assert r.exit_code == 2 and "is a regular file" in " ".join(r.stderr.split())

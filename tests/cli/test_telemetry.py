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

"""The telemetry database: round trip of cycles and events, restart appends, `kill -9` of a real
writer process at ten seeded random moments (intact file, contiguous rows, nothing committed lost),
a newer schema refused, bad records refused before they touch the file."""

from __future__ import annotations

import datetime as dt
import os
import selectors
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import cabletrack
from cabletrack.runtime.states import Event
from cabletrack.runtime.telemetry import (SCHEMA_VERSION, CycleRecord, TelemetryError, TelemetryWriter, read_cycles,
                                          read_events, read_meta, schema_version)

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
CABLES = [f"c{i}" for i in range(8)]


def pose(rng) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.5, 3)).as_matrix()
    T[:3, 3] = rng.normal(0, 5, 3)
    return T


def records(n, seed=0) -> list[CycleRecord]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        A = rng.normal(size=(6, 6))
        out.append(CycleRecord(
            time=T0 + dt.timedelta(seconds=0.1 * k, microseconds=7), state=["TRACKING", "HOLD"][k % 2],
            target_T_W_R=pose(rng), measured_T_W_R=pose(rng) if k % 3 else None,
            measured_valid=None if k % 3 == 0 else bool(k % 2), measured_covariance=A @ A.T * 1e-6 if k % 3 else None,
            commands_m=rng.uniform(5, 35, 8), drum_angles_rad=rng.uniform(-50, 50, 8),
            tensions_n=None if k % 4 == 0 else np.where(np.arange(8) == 3, np.nan, rng.uniform(500, 3e4, 8)),
            latency_s={"grouping": 1e-4 * k, "pose": 0.01, "control": 0.002}))
    return out


def test_round_trip(tmp_path):
    db = tmp_path / "t.sqlite"
    recs = records(25)
    evs = [Event(T0, "transition", "IDLE", "TRACKING", "operator track"),
           Event(T0 + dt.timedelta(seconds=1.5), "transition", "TRACKING", "HOLD", "pose: 3 LEDs seen")]
    with TelemetryWriter(db, cables=CABLES, settings={"speed": 60}) as w:
        for k, r in enumerate(recs):
            assert w.write_cycle(r) == k
            if k in (0, 15):
                w.write_event(evs[k // 15], cycle=k)
    df = read_cycles(db)
    assert list(df["cycle"]) == list(range(25))
    assert df["time_utc"].dt.tz is not None
    for k, r in enumerate(recs):
        row = df.iloc[k]
        assert row["time_utc"].to_pydatetime() == r.time and row["state"] == r.state
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([row[f"target_q{c}"] for c in "xyzw"]).as_matrix()
        T[:3, 3] = [row[f"target_{c}_m"] for c in "xyz"]
        np.testing.assert_allclose(T, r.target_T_W_R, atol=1e-12)
        if r.measured_T_W_R is None:
            assert np.isnan(row["measured_x_m"]) and row["measured_covariance"] is None
            assert row["measured_valid"] is pd_na()
        else:
            assert row["measured_x_m"] == r.measured_T_W_R[0, 3] and row["measured_valid"] == r.measured_valid
            np.testing.assert_array_equal(row["measured_covariance"], r.measured_covariance)  # exact: JSON repr
        np.testing.assert_array_equal(row["commands_m"], r.commands_m)
        np.testing.assert_array_equal(row["drum_angles_rad"], r.drum_angles_rad)
        if r.tensions_n is None:
            assert row["tensions_n"] is None
        else:
            np.testing.assert_array_equal(row["tensions_n"], r.tensions_n)  # NaN (not measured) survives
        assert row["latency_s"] == r.latency_s
    ev = read_events(db)
    assert list(ev["reason"]) == [e.reason for e in evs] and list(ev["cycle"]) == [0, 15]
    assert [t.to_pydatetime() for t in ev["time_utc"]] == [e.time for e in evs]
    meta = read_meta(db)
    assert meta["schema_version"] == SCHEMA_VERSION and meta["cables"] == CABLES
    assert meta["provenance"]["settings"] == {"speed": 60}
    assert meta["provenance"]["versions"]["cabletrack"] == cabletrack.__version__
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    # the covariance is queryable in SQL
    assert con.execute("SELECT json_extract(measured_covariance, '$[3][3]') FROM cycles WHERE cycle=1").fetchone()[0] \
        == recs[1].measured_covariance[3, 3]
    con.close()


def pd_na():
    import pandas as pd

    return pd.NA


def test_restart_appends_contiguously_and_keeps_the_cables(tmp_path):
    db = tmp_path / "t.sqlite"
    recs = records(10)
    with TelemetryWriter(db, cables=CABLES) as w:
        for r in recs[:4]:
            w.write_cycle(r)
    with TelemetryWriter(db) as w:  # a restart: the cables come from the database
        assert w.cables == CABLES and w.next_cycle == 4
        last = w.last_cycle()
        np.testing.assert_array_equal(last["commands_m"], recs[3].commands_m)  # where a restart resumes from
        for r in recs[4:]:
            w.write_cycle(r)
    assert list(read_cycles(db)["cycle"]) == list(range(10))
    with pytest.raises(TelemetryError, match="holds cables"):
        TelemetryWriter(db, cables=["a", "b"])


def test_identified_models_round_trip_and_survive_a_restart(tmp_path):
    """The models table: none before the first model (read_models empty, last_model None); a model
    written with a cycle reads back exactly (its record rebuilds the Identification), and a restarted
    writer finds the last one."""
    from cabletrack.cdpr.identify import Identification
    from cabletrack.runtime.telemetry import flat_tables, read_models

    db = tmp_path / "t.sqlite"
    rng = np.random.default_rng(3)
    idents = [Identification([f"p{i}" for i in range(5)], ["m"] * 5, rng.normal(0, 1e-3, 5), np.eye(5),
                             rng.uniform(1e-4, 1e-3, 5), np.full(5, 0.05), np.ones(5), [], {"rms_mm": 0.8 + k})
              for k in range(2)]
    with TelemetryWriter(db, cables=CABLES) as w:
        for k, r in enumerate(records(3)):
            c = w.write_cycle(r)
            if k == 0:
                assert w.last_model() is None
            else:
                w.write_model(r.time, c, "catenary", "compliant", idents[k - 1])
    assert [m["cycle"] for m in read_models(db)] == [1, 2]
    with TelemetryWriter(db) as w:  # a restart
        last = w.last_model()
    assert last["cycle"] == 2 and last["towers"] == "compliant" and last["time_utc"] == records(3)[2].time
    back = Identification.from_record(last["identification"])
    np.testing.assert_array_equal(back.estimate, idents[1].estimate)
    np.testing.assert_array_equal(back.sigma, idents[1].sigma)
    assert back.names == idents[1].names and back.info == {"rms_mm": 1.8}
    flat = flat_tables(db)["models"]  # `telemetry export`: a row per model, a column per parameter
    assert list(flat["cycle"]) == [1, 2] and list(flat["rms_mm"]) == [0.8, 1.8]
    assert flat["estimate.p3"].tolist() == [idents[0].estimate[3], idents[1].estimate[3]]
    with TelemetryWriter(tmp_path / "none.sqlite", cables=CABLES) as w:
        w.write_cycle(records(1)[0])
    assert read_models(tmp_path / "none.sqlite") == []
    assert "models" not in flat_tables(tmp_path / "none.sqlite")
    for bad in ({"names": ["a"]}, {**last["identification"], "estimate": [0.0]},
                {**last["identification"], "sigma": [float("nan")] * 5}):
        with pytest.raises(ValueError, match="identification record"):
            Identification.from_record(bad)


def test_bad_records_are_refused_before_the_file_is_touched(tmp_path):
    db = tmp_path / "t.sqlite"
    with TelemetryWriter(db, cables=CABLES) as w:
        w.write_cycle(records(1)[0])
        with pytest.raises(TelemetryError, match=r"commands_m must have shape \(8,\)"):
            w.write_cycle(CycleRecord(T0, "TRACKING", commands_m=np.zeros(7)))
        with pytest.raises(TelemetryError, match="timezone-aware"):
            w.write_cycle(CycleRecord(T0.replace(tzinfo=None), "TRACKING"))
        with pytest.raises(TelemetryError, match=r"\(4, 4\) pose"):
            w.write_cycle(CycleRecord(T0, "TRACKING", target_T_W_R=np.eye(3)))
        assert w.write_cycle(CycleRecord(T0, "IDLE")) == 1  # numbering is not broken by a refusal
    assert list(read_cycles(db)["cycle"]) == [0, 1]
    with pytest.raises(ValueError, match="batch"):
        TelemetryWriter(tmp_path / "u.sqlite", batch=0)


def test_batched_commits(tmp_path):
    """With batch = 4, a reader sees the cycles only in whole batches (and all of them after close)."""
    db = tmp_path / "t.sqlite"
    w = TelemetryWriter(db, cables=CABLES, batch=4)
    seen = []
    for r in records(10):
        w.write_cycle(r)
        seen.append(len(read_cycles(db)))
    w.close()
    assert seen == [0, 0, 0, 4, 4, 4, 4, 8, 8, 8] and len(read_cycles(db)) == 10


def test_a_newer_schema_is_refused(tmp_path):
    db = tmp_path / "t.sqlite"
    with TelemetryWriter(db, cables=CABLES) as w:
        w.write_cycle(records(1)[0])
    con = sqlite3.connect(db)
    con.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION + 1),))
    con.commit()
    con.close()
    msg = rf"schema version {SCHEMA_VERSION + 1}, newer than the version {SCHEMA_VERSION}"
    for read in (read_cycles, read_events, read_meta, schema_version):
        with pytest.raises(TelemetryError, match=msg):
            read(db)
    with pytest.raises(TelemetryError, match=msg):
        TelemetryWriter(db)  # nor appended to


def test_not_a_telemetry_database(tmp_path):
    other = tmp_path / "other.sqlite"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE x (a)")
    con.commit()
    con.close()
    with pytest.raises(TelemetryError, match="not a cabletrack telemetry database"):
        read_cycles(other)
    (tmp_path / "text.sqlite").write_text("hello, not a database\n" * 100)
    with pytest.raises(TelemetryError, match="not a cabletrack telemetry database"):
        read_cycles(tmp_path / "text.sqlite")
    with pytest.raises(TelemetryError, match="no telemetry database"):
        read_cycles(tmp_path / "absent.sqlite")
    assert not (tmp_path / "absent.sqlite").exists()  # reading never creates a file


CHILD = textwrap.dedent("""
    import datetime as dt, sys
    import numpy as np
    from cabletrack.runtime.states import Event
    from cabletrack.runtime.telemetry import CycleRecord, TelemetryWriter
    T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
    w = TelemetryWriter(sys.argv[1], cables=[f"c{i}" for i in range(8)])
    rng = np.random.default_rng(int(sys.argv[2]))
    k = w.next_cycle
    while True:
        A = rng.normal(size=(6, 6))
        c = w.write_cycle(CycleRecord(T0 + dt.timedelta(seconds=0.1 * k), "TRACKING", target_T_W_R=np.eye(4),
                                      measured_T_W_R=np.eye(4), measured_valid=True, measured_covariance=A @ A.T,
                                      commands_m=rng.uniform(5, 35, 8), drum_angles_rad=rng.uniform(0, 9, 8),
                                      latency_s={"pose": 0.01}))
        if k % 7 == 3:
            w.write_event(Event(T0, "transition", "TRACKING", "HOLD", f"cycle {k}"), cycle=c)
        print(c, flush=True)  # reported only once committed
        k += 1
""")


def _lines_until_killed(proc: subprocess.Popen, delay_s: float, deadline_s: float = 20.0) -> list[int]:
    """Read the child's reported cycles; SIGKILL it ``delay_s`` after its first report. Bounded in time."""
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    buf, start, kill_at = b"", time.monotonic(), None
    while True:
        now = time.monotonic()
        if now - start > deadline_s:
            proc.kill()
            proc.wait(timeout=10)
            raise AssertionError(f"the writer did not report a cycle within {deadline_s} s")
        if kill_at is not None and now >= kill_at:
            os.kill(proc.pid, signal.SIGKILL)
            break
        if sel.select(timeout=0.005):
            chunk = os.read(proc.stdout.fileno(), 65536)
            if not chunk:
                raise AssertionError(f"the writer exited by itself: {proc.stderr.read().decode()[-2000:]}")
            buf += chunk
            if kill_at is None and b"\n" in buf:
                kill_at = time.monotonic() + delay_s
    assert proc.wait(timeout=10) == -signal.SIGKILL
    buf += proc.stdout.read()
    sel.close()
    return [int(x) for x in buf.split(b"\n")[:-1]]  # the last piece may be a half-written line


def test_kill_9_at_ten_random_moments(tmp_path):
    """A real writer process, killed with SIGKILL at seeded random moments, ten times on one database
    (each restart appends): the file opens, ``PRAGMA integrity_check`` is ok, the cycles are contiguous
    from 0, every cycle the writer reported as committed is there, and at most the one it was
    writing beyond that (committed, not yet reported) is too."""
    seed = 20261217
    rng = np.random.default_rng(seed)
    db = tmp_path / "killed.sqlite"
    env = dict(os.environ, PYTHONPATH=str(Path(cabletrack.__file__).parents[1]))
    (tmp_path / "child.py").write_text(CHILD)
    for trial in range(10):
        delay = float(rng.uniform(0.0, 0.15))
        proc = subprocess.Popen([sys.executable, str(tmp_path / "child.py"), str(db), str(trial)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        try:
            reported = _lines_until_killed(proc, delay)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
            proc.stdout.close()
            proc.stderr.close()
        con = sqlite3.connect(db)
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok", f"seed {seed}, trial {trial}"
        con.close()
        cycles = list(read_cycles(db)["cycle"])
        assert cycles == list(range(len(cycles))), f"seed {seed}, trial {trial}: not contiguous"
        assert reported and cycles[-1] in (reported[-1], reported[-1] + 1), \
            f"seed {seed}, trial {trial}, delay {delay:.3f} s: last reported {reported[-1]}, in the file {cycles[-1]}"
        ev = read_events(db)
        assert set(ev["cycle"]) <= set(cycles)  # an event is committed with its cycle


def test_runs_and_version_1_files(tmp_path):
    from cabletrack.runtime.telemetry import read_runs

    db = tmp_path / "t.sqlite"
    for n in (3, 2):
        with TelemetryWriter(db, cables=CABLES, settings={"n": n}) as w:
            for r in records(n):
                w.write_cycle(r)
    runs = read_runs(db)
    assert list(runs["run"]) == [0, 1] and list(runs["first_cycle"]) == [0, 3]
    assert list(runs["resumed"]) == [False, True] and runs["provenance"][1]["settings"] == {"n": 2}
    # a version-1 file: read (one run), never appended to
    con = sqlite3.connect(db)
    con.execute("UPDATE meta SET value='1' WHERE key='schema_version'")
    con.execute("DROP TABLE runs")
    con.commit()
    con.close()
    assert len(read_cycles(db)) == 5 and list(read_runs(db)["first_cycle"]) == [0]
    with pytest.raises(TelemetryError, match="schema version 1; this cabletrack appends to version 2 only"):
        TelemetryWriter(db, cables=CABLES)


def test_a_pose_without_numbers_is_null(tmp_path):
    db = tmp_path / "t.sqlite"
    with TelemetryWriter(db, cables=CABLES) as w:
        w.write_cycle(CycleRecord(T0, "HOLD", measured_T_W_R=np.full((4, 4), np.nan), measured_valid=False))
    row = read_cycles(db).iloc[0]
    assert row[["measured_x_m", "measured_qw"]].isna().all() and not row["measured_valid"]  # NULL

"""`cabletrack run`: a bad configuration is an error before anything starts (no telemetry file); a
SIGTERM of the running service brings the receiver to STOW, closes the database and exits 0."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

from typer.testing import CliRunner

import cabletrack
from cabletrack.cli.main import app
from cabletrack.runtime.telemetry import read_cycles, read_events

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()


def test_bad_config_fails_before_start(tmp_path):
    db = tmp_path / "run.sqlite"
    cfg = tmp_path / "run.toml"
    cfg.write_text(f'plant = "mosaic-30m"\ncameras = ["e-low", "nope"]\n[telemetry]\npath = "{db}"\n')
    r = runner.invoke(app, ["run", "--config", str(cfg)])
    assert r.exit_code == 2 and "unknown camera(s) ['nope']" in " ".join(r.stderr.split())
    cfg.write_text('plant = "mosaic-30m"\n[rates]\nframe_rate = 10\n')
    r = runner.invoke(app, ["run", "--config", str(cfg), "--telemetry", str(db)])
    assert r.exit_code == 2 and "frame_rate" in r.stderr
    r = runner.invoke(app, ["run", "--plant", "mosaic-30m", "--start", "2026-06-21T12:00:00", "--telemetry", str(db)])
    assert r.exit_code == 2 and "no UTC offset" in " ".join(r.stderr.split())
    assert not db.exists()


def _cycles(db: Path) -> int:
    try:
        con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True, timeout=1)
        try:
            return con.execute("SELECT COUNT(*) FROM cycles").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def test_sigterm_stows_and_exits_cleanly(tmp_path):
    db = tmp_path / "run.sqlite"
    src = str(Path(cabletrack.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "cabletrack.cli.main", "run", "--plant", "mosaic-30m",
                             "--start", "2026-06-21T12:00:00Z", "--hours", "1", "--speed", "20",
                             "--frame-rate", "1", "--telemetry", str(db)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while _cycles(db) < 4:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the service did not start cycling"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, err
    assert "stopped: safe state" in out
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
    assert not Path(str(db) + "-wal").exists() or Path(str(db) + "-wal").stat().st_size == 0  # checkpointed
    ev = read_events(db)
    last = ev.iloc[-1]
    assert last["kind"] == "shutdown" and last["to_state"] == "STOW" and "SIGTERM" in last["reason"]
    stow = ev[(ev["kind"] == "transition") & (ev["to_state"] == "STOW")]
    assert len(stow) == 1 and stow.iloc[0]["reason"] == "operator"
    assert read_cycles(db)["state"].iloc[-1] == "STOW"

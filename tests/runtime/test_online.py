"""runtime.online: the online identifier's fits in a child process beside the live cycle."""

from __future__ import annotations

import json
import os
import re
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import cabletrack
from cabletrack.cdpr.identify import identified_model, parameter_names
from cabletrack.control.nominal import home_lengths
from cabletrack.control.online_identification import OnlineIdentificationConfig, OnlineIdentifier
from cabletrack.optics import trajectory
from cabletrack.runtime.online import BackgroundIdentification

COV = np.diag([1e-8] * 3 + [1e-6] * 3)


def _identifier(mosaic):
    """An identifier (straight cables, rigid towers, no camera errors: a fit of seconds) with 40 samples
    of a plant whose homing is 1.5 to -2 mm off, at aim poses of June 21 every 30 s."""
    from cabletrack.cdpr.identify import Identification

    names, units = parameter_names(mosaic)
    x = np.zeros(len(names))
    x[5::7] = np.linspace(0.0015, -0.002, len(mosaic.cables))  # the length offsets
    p = len(x)
    truth = identified_model(mosaic, Identification(names, units, x, np.eye(p), np.ones(p), np.ones(p), np.ones(p),
                                                    [], {}), kinematics="straight",
                             home_lengths_m=home_lengths(mosaic, "straight"))
    aims = trajectory(mosaic, pd.date_range("2026-06-21T10:00Z", periods=40, freq="30s"))[1].T_W_R
    cfg = OnlineIdentificationConfig(every_s=600.0, sample_every_s=30.0, min_samples=20, max_samples=40,
                                     camera_errors=False)
    online = OnlineIdentifier(mosaic, "straight", "rigid", cfg, home_lengths_m=home_lengths(mosaic, "straight"))
    rows = []
    for k, T in enumerate(aims):
        r = truth.ik(T, np.zeros(3))
        rows.append((30.0 * k, T, r.unstretched_lengths, r.tensions))
    return online, rows


def test_a_fit_in_the_child_is_the_fit_here(mosaic):
    """The same samples fitted in the child process (spawned, a fresh interpreter) and here: the same
    parameters to 1e-9 and the same verdict (taken: the offsets explain the lengths)."""
    here, rows = _identifier(mosaic)
    there = BackgroundIdentification(_identifier(mosaic)[0])
    try:
        started, upd_here = [], None
        for t, T, L, F in rows:
            here.offer(t, 30.0, T, COV, L, F, np.nan)
            started.append(there.offer(t, 30.0, T, COV, L, F, np.nan))
            if started[-1]:  # the child's fit began with these samples: the same fit here
                upd_here = here.fit()
        assert sum(started) == 1 and there.running
        deadline = time.monotonic() + 120
        upd = None
        while upd is None:
            assert time.monotonic() < deadline, "the child gave no outcome in 120 s"
            time.sleep(0.05)
            upd = there.poll()
        assert upd.accepted and upd_here.accepted, (upd.reason, upd_here.reason)
        np.testing.assert_allclose(upd.identification.estimate, upd_here.identification.estimate, atol=1e-9)
        assert upd.rms_after_mm < 0.05 * upd.rms_before_mm
        assert not there.running and there.poll() is None
    finally:
        there.close()


def test_close_stops_the_child(mosaic):
    """close() ends the child while it fits (by its process handle): its process is gone at once."""
    online, rows = _identifier(mosaic)
    bg = BackgroundIdentification(online)
    for t, T, L, F in rows:
        bg.offer(t, 30.0, T, COV, L, F, np.nan)
    assert bg.running
    pid = bg.pid
    os.kill(pid, 0)  # alive
    bg.close()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert bg.poll() is None and bg.pid is None


def _run(db, hours: float, *extra: str) -> None:
    """`cabletrack run` on the twin from 10:00 UTC June 21 at once (1 frame/s), in its own process."""
    src = str(Path(cabletrack.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-m", "cabletrack.cli.main", "run", "--plant", "mosaic-30m",
                           "--start", "2026-06-21T10:00:00Z", "--hours", str(hours), "--speed", "max", "--frame-rate",
                           "1", "--telemetry", str(db), "--json", "--no-web", *extra],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]


def _drum_steps(con):
    """The cycles with a command and the largest step of a cable from the command before [m]."""
    rows = con.execute("SELECT cycle, commands_m FROM cycles WHERE commands_m IS NOT NULL ORDER BY cycle").fetchall()
    L = np.array([json.loads(r[1]) for r in rows])
    return np.array([r[0] for r in rows])[1:], np.abs(np.diff(L, axis=0)).max(axis=1)


def test_the_live_service_swaps_in_the_identified_model(tmp_path):
    """`cabletrack run` on the twin, 1.5 h at once (1 frame/s), identifying every 20 min of tracking: a fit
    in the child replaces the controller's model (the length residuals drop tenfold), and the drums
    do not jump at the swap (the largest step of a cable there is within twice the run's median).
    Restarted on its telemetry for two more hours, it continues with the last model it took (the
    telemetry's models): the next fit's residuals before it are the identified model's (a few mm,
    not the nominal model's 30), and the drums do not jump at the restart either. A restart that does
    not identify online says it runs the nominal model."""
    from cabletrack.cdpr.identify import Identification
    from cabletrack.runtime.telemetry import read_models

    db = tmp_path / "t.sqlite"
    _run(db, 1.5, "--identify-online", "20min")
    con = sqlite3.connect(db)
    try:
        ev = con.execute("SELECT cycle, reason FROM events WHERE kind = 'model-identified'").fetchall()
        assert ev, con.execute("SELECT kind, reason FROM events WHERE kind LIKE 'model%'").fetchall()
        before, after = (float(v) for v in re.search(r"([\d.]+) -> ([\d.]+) mm", ev[0][1]).groups())
        assert after < 0.1 * before, ev[0][1]
        cyc, step = _drum_steps(con)
    finally:
        con.close()
    i = int(np.flatnonzero(cyc == ev[0][0])[0])
    assert step[i - 1:i + 2].max() < 2 * np.median(step), (step[i - 3:i + 3], np.median(step))
    models = read_models(db)
    assert [m["cycle"] for m in models] == [e[0] for e in ev]
    last = Identification.from_record(models[-1]["identification"])
    assert last.names[-1].startswith("cam_z[") and np.all(np.isfinite(last.estimate))

    _run(db, 3.5, "--identify-online", "20min")  # the restart, for 2 h more (a fit takes seconds of the wall: minutes here)
    con = sqlite3.connect(db)
    try:
        rows = con.execute("SELECT cycle, kind, reason FROM events WHERE kind IN ('restart', 'model-restored', "
                           "'model-identified', 'model-kept') ORDER BY event").fetchall()
        cyc, step = _drum_steps(con)
    finally:
        con.close()
    kinds = [r[1] for r in rows]
    k = kinds.index("restart")
    assert kinds[k + 1] == "model-restored" and f"(cycle {models[-1]['cycle']})" in rows[k + 1][2], rows[k:]
    after_restart = [r for r in rows[k + 2:] if r[1] in ("model-identified", "model-kept")]
    assert after_restart, rows[k:]
    before = float(re.search(r"([\d.]+) -> [\d.]+ mm", after_restart[0][2]).group(1))
    assert before < 5.0, after_restart[0]  # the nominal model's were 30 mm and more
    j = int(np.flatnonzero(cyc > rows[k][0])[0])  # the first command after the restart
    assert step[j] < 2 * np.median(step), (step[j - 2:j + 3], np.median(step))

    _run(db, 3.6)  # without online identification: the nominal model, and an event saying so
    con = sqlite3.connect(db)
    try:
        last_ev = con.execute("SELECT kind, reason FROM events WHERE kind LIKE 'model-%' ORDER BY event DESC "
                              "LIMIT 1").fetchone()
    finally:
        con.close()
    assert last_ev[0] == "model-not-restored" and "does not identify online" in last_ev[1], last_ev


def test_the_identification_settings_are_checked():
    """[identification] every_s below a minute is refused naming the key; none (the default) is off;
    `run --identify-online 10s` is refused before anything starts."""
    from typer.testing import CliRunner

    from cabletrack.cli.main import app
    from cabletrack.runtime.config import RunConfigError, run_config_from_dict

    assert run_config_from_dict({"plant": "mosaic-30m"}).identification.online_config() is None
    cfg = run_config_from_dict({"plant": "mosaic-30m", "identification": {"every_s": 1800}}).identification
    assert cfg.online_config().every_s == 1800 and cfg.online_config().camera_errors
    with pytest.raises(RunConfigError, match="identification.every_s"):
        run_config_from_dict({"plant": "mosaic-30m", "identification": {"every_s": 10}})
    r = CliRunner().invoke(app, ["run", "--plant", "mosaic-30m", "--hours", "0.1", "--no-web", "--identify-online", "10s"])
    assert r.exit_code != 0 and "--identify-online" in r.output and "at least" in r.output

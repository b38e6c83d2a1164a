"""Faults on the runtime, each on the twin (its documented fault injection) and checked against the
state machine's rules and the twin's truth: bad poses (HOLD, then STOW after the pose timeout, resume),
a drive that stops answering (ESTOP, latched; the operator's reset once it answers again; the latch
survives a restart), a gust (STOW, resume when calm for calm_s), and on real `cabletrack run`
processes: `kill -9` at ten seeded random moments (intact database, the restart resumes, no command
jump larger than one control step's rate limit) ending with a SIGTERM (safe state, exit 0).
A camera that stops sending is tests/runtime/test_cycle.py's."""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import cabletrack
from cabletrack.runtime.backends import SourceClock
from cabletrack.runtime.config import default_config, resolve
from cabletrack.runtime.cycle import Backends, Cycle
from cabletrack.runtime.operator import OperatorChannel
from cabletrack.runtime.resume import resume_cycle
from cabletrack.runtime.states import Command
from cabletrack.runtime.telemetry import TelemetryWriter, read_cycles, read_events, read_runs
from cabletrack.runtime.twin import twin_backends

START = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def at(s: float) -> dt.datetime:
    return START + dt.timedelta(seconds=s)


def setup(path, minutes: float, *, timeouts: dict | None = None, resume_from: dt.datetime | None = None):
    cfg = default_config("mosaic-30m", "twin", start_utc=START, end_utc=at(60 * minutes), speed="max")
    cfg = cfg.model_copy(update={"rates": cfg.rates.model_copy(update={"frame_rate_hz": 1.0}),
                                 "timeouts": cfg.timeouts.model_copy(update=timeouts or {})})
    cfg, plant = resolve(cfg)
    clock = SourceClock(resume_from or at(-300))
    frames, drives, weather, world = twin_backends(cfg, plant, clock, from_time=resume_from)
    writer = TelemetryWriter(path, cables=drives.cables)
    op = OperatorChannel()
    cycle = Cycle(cfg, plant, Backends(frames, drives, weather, clock, world.truth), writer, operator=op)
    return cycle, frames, drives, world, writer, op


def transitions(db) -> list[tuple[float, str, str, str]]:
    ev = read_events(db)
    tr = ev[ev["kind"] == "transition"]
    return [((t - pd.Timestamp(START)).total_seconds(), a, b, r)
            for t, a, b, r in zip(tr["time_utc"], tr["from_state"], tr["to_state"], tr["reason"])]


def test_bad_poses_hold_then_stow_then_resume(tmp_path):
    db = tmp_path / "poses.sqlite"
    cycle, frames, *_, writer, _ = setup(db, 3.5)
    for cam in frames.cameras:  # every camera's blobs wrong from 60 s to 130 s
        # (blank: the pose's cold start on scattered blobs takes seconds to minutes a set)
        frames.corrupt(cam, at(60), at(130), how="blank")
    cycle.run()
    writer.close()
    tr = transitions(db)
    assert [(a, b) for _, a, b, _ in tr] == [("IDLE", "TRACKING"), ("TRACKING", "HOLD"), ("HOLD", "STOW"),
                                             ("STOW", "TRACKING")]
    (t_hold, _, _, why_hold), (t_stow, _, _, why_stow), (t_back, *_) = tr[1:]
    assert t_hold == 60 and why_hold.startswith("pose")  # the first cycle with bad blobs
    # the pose watchdog: no valid pose for more than pose_s = 30 s since the last valid one (55 s)
    assert t_stow == 90 and "no valid pose for" in why_stow
    assert t_back == 130  # the first good frames: a valid pose clears the flag
    df = read_cycles(db)
    bad = df[(df["time_utc"] >= pd.Timestamp(at(60))) & (df["time_utc"] < pd.Timestamp(at(130)))]
    assert not bad["measured_valid"].any()


def test_drive_stops_answering_estop_then_reset(tmp_path):
    db = tmp_path / "drive.sqlite"
    cycle, _, drives, _, writer, op = setup(db, 3)
    drives.stop_answering(at(60), at(100))
    cycle.commission()
    command, t_end = Command.TRACK, at(180)
    while cycle.time_of(cycle.k) <= t_end:
        t = cycle.time_of(cycle.k)
        if t in (at(90), at(120)):
            op.submit("reset", user="ops", source="test")  # at 90 s the drives are still quiet: refused
        if t == at(125):
            op.submit("track", user="ops", source="test")
        cycle.step(command, request=op.take())
        command = None
    writer.close()
    tr = transitions(db)
    assert [(a, b) for _, a, b, _ in tr] == [("IDLE", "TRACKING"), ("TRACKING", "ESTOP"), ("ESTOP", "IDLE"),
                                             ("IDLE", "TRACKING")]
    # quiet since 60 s: the feedback is older than the drive timeout (the control period, 5 s) at 70 s
    assert tr[1][0] == 70 and "drives: no feedback" in tr[1][3]
    assert tr[2][0] == 120 and tr[2][3] == "operator reset" and tr[3][0] == 125
    ev = read_events(db)
    refused = ev[ev["kind"] == "refused"]
    assert len(refused) == 1 and "still: drives" in refused.iloc[0]["reason"]
    assert (ev["kind"] == "command").sum() == 3 and "reset by ops via test" in set(ev["reason"])
    df = read_cycles(db)
    idle = df[df["state"].isin(["ESTOP", "IDLE"])]
    assert idle["commands_m"].isna().all()  # nothing sent while latched
    # the resume after the reset continues from the last command sent, within the rate limit
    sent = df[df["commands_m"].notna()]
    before = sent[sent["time_utc"] < pd.Timestamp(at(70))].iloc[-1]["commands_m"]
    after = sent[sent["time_utc"] >= pd.Timestamp(at(125))].iloc[0]["commands_m"]
    assert np.abs(after - before).max() <= cycle.plant.winch.max_speed_m_s * 5.0


def test_estop_latch_survives_a_restart(tmp_path):
    db = tmp_path / "latch.sqlite"
    cycle, _, drives, _, writer, _ = setup(db, 1.5)
    drives.stop_answering(at(30), at(3600))
    cycle.run()
    writer.close()
    assert read_cycles(db)["state"].iloc[-1] == "ESTOP"
    # a restarted service (the drives answer again): ESTOP stays until the operator's reset
    last = read_cycles(db).iloc[-1]
    cycle2, _, _, _, writer2, op = setup(db, 3, resume_from=at(95))
    writer2.event(resume_cycle(cycle2, writer2.last_cycle(), run=writer2.run), cycle=int(last["cycle"]))
    cycle2.commission()  # a fresh twin (no state kept): its drums parked at the stow
    for j in range(6):
        if j == 3:
            op.submit("reset", user="ops")
        cycle2.step(None, request=op.take())
    writer2.close()
    df = read_cycles(db)
    after = df[df["time_utc"] > last["time_utc"]]
    assert list(after["state"]) == ["ESTOP"] * 3 + ["IDLE"] * 3
    assert (after["time_utc"].iloc[0] - last["time_utc"]).total_seconds() == 5.0  # the next period
    ev = read_events(db)
    assert ev[ev["kind"] == "restart"].iloc[0]["reason"].endswith("ESTOP stays latched until a reset")
    runs = read_runs(db)
    assert list(runs["resumed"]) == [False, True] and runs["first_cycle"].iloc[1] == last["cycle"] + 1


def test_gust_stows_then_resumes_when_calm(tmp_path):
    db = tmp_path / "gust.sqlite"
    cycle, _, _, world, writer, _ = setup(db, 4, timeouts={"calm_s": 60.0})
    world.gust(at(60), at(90), 22.0)  # above the design wind (15 m/s)
    cycle.run()
    writer.close()
    tr = transitions(db)
    assert [(a, b) for _, a, b, _ in tr] == [("IDLE", "TRACKING"), ("TRACKING", "STOW"), ("STOW", "TRACKING")]
    assert tr[1][0] == 60 and "wind 22 m/s above the design wind 15 m/s" in tr[1][3]
    # calm (<= 80 % of the design wind) from 90 s: 60 s of it are needed
    assert tr[2][0] == 150


# --- real processes -------------------------------------------------------------------------------

def _cycles(db: Path) -> int:
    try:
        con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True, timeout=1)
        try:
            return con.execute("SELECT COUNT(*) FROM cycles").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def _service(db: Path) -> subprocess.Popen:
    src = str(Path(cabletrack.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen([sys.executable, "-m", "cabletrack.cli.main", "run", "--plant", "mosaic-30m",
                             "--start", "2026-06-21T12:00:00Z", "--hours", "1", "--speed", "max", "--frame-rate", "1",
                             "--telemetry", str(db), "--json", "--no-web"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_cycles(proc, db, n, deadline):
    while _cycles(db) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the service did not cycle"
        time.sleep(0.05)


@pytest.mark.timeout(900)  # about 60 s on an idle 2-core machine; far more under load
def test_kill_9_ten_times_then_sigterm(tmp_path):
    db = tmp_path / "run.sqlite"
    rng = np.random.default_rng(14)  # the seed of the kill moments
    delays = rng.uniform(0.0, 1.5, 10)
    kills = []  # (cycles committed before the kill)
    proc = None
    try:
        for delay in delays:
            proc = _service(db)
            _wait_cycles(proc, db, _cycles(db) + 1, time.monotonic() + 300)
            time.sleep(delay)
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
            assert proc.returncode == -signal.SIGKILL
            con = sqlite3.connect(db)
            assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok", f"corrupt after kill {len(kills)}"
            con.close()
            kills.append(_cycles(db))
        proc = _service(db)  # the last restart runs until a SIGTERM
        _wait_cycles(proc, db, kills[-1] + 3, time.monotonic() + 300)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, err
    res = json.loads(out)
    assert res["resumed"] and res["stopped"] and res["state"] == "STOW"
    df = read_cycles(db)
    assert list(df["cycle"]) == list(range(len(df)))  # contiguous across the eleven runs
    assert (df["time_utc"].diff().dt.total_seconds().dropna() > 0).all()  # time goes on
    runs = read_runs(db)
    assert len(runs) == 11 and list(runs["resumed"]) == [False] + [True] * 10
    ev = read_events(db)
    restarts = ev[ev["kind"] == "restart"]
    assert len(restarts) == 10
    assert (ev["kind"] == "shutdown").sum() == 1 and ev.iloc[-1]["kind"] == "shutdown"
    assert ev.iloc[-1]["to_state"] == "STOW"
    # no command jump at a restart larger than one control step's rate limit (max_speed * period);
    # the last command before each kill is the last recorded one
    limit = 0.1 * 5.0
    c = {int(k): v for k, v in zip(df["cycle"], df["commands_m"]) if v is not None}
    jumps = []
    for first in runs["first_cycle"].iloc[1:]:
        before = max(k for k in c if k < first)
        after = min(k for k in c if k >= first)
        jumps.append(float(np.abs(c[after] - c[before]).max()))
    assert max(jumps) <= limit, jumps
    # and the resumed runs track: the restart did not fall back to a slew from the stow
    resumed = df[(df["cycle"] >= runs["first_cycle"].iloc[1]) & (df["cycle"] < runs["first_cycle"].iloc[-1])]
    assert (resumed["state"] == "TRACKING").mean() > 0.9  # (the last run stows on its SIGTERM)
    print(f"kill -9 after cycles {kills}; restart jumps {np.round(np.array(jumps) * 1e3, 2)} mm "
          f"(limit {limit * 1e3:.0f} mm)")

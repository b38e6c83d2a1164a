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
                             "--start", "2026-06-21T12:00:00Z", "--hours", "1", "--speed", "5",
                             "--frame-rate", "1", "--telemetry", str(db), "--no-web"],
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


def test_bad_config_more_fails_before_start(tmp_path):
    db = tmp_path / "run.sqlite"
    cfg = tmp_path / "run.toml"
    cfg.write_text('plant = "mosaic-30m"\n[backend]\nframes = "replay"\ndrives = "none"\n'
                   f'[replay]\nframes = "absent.jsonl"\n[telemetry]\npath = "{db}"\n')
    r = runner.invoke(app, ["run", "--config", str(cfg)])
    err = " ".join(r.stderr.split())
    assert r.exit_code == 2 and "replay.frames" in err and "absent.jsonl" in err and "no such file" in err
    (tmp_path / "file").write_text("x")
    r = runner.invoke(app, ["run", "--plant", "mosaic-30m", "--start", "2026-06-21T12:00:00Z",
                            "--telemetry", str(tmp_path / "file" / "run.sqlite")])
    err = " ".join(r.stderr.split())
    assert r.exit_code == 2 and "telemetry.path" in err and "is a regular file, not a folder" in err
    r = runner.invoke(app, ["run", "--plant", "mosaic-30m", "--start", "2026-06-21T12:00:00Z", "--speed", "-3",
                            "--telemetry", str(db)])
    assert r.exit_code == 2 and "--speed must be a number > 0" in " ".join(r.stderr.split())
    assert not db.exists()
    (tmp_path / "id.json").write_text('{"plant": "lab-1to15", "parameters": []}')
    r = runner.invoke(app, ["run", "--plant", "mosaic-30m", "--start", "2026-06-21T12:00:00Z", "--telemetry", str(db),
                            "--model", str(tmp_path / "id.json"), "--no-web"])
    err = " ".join(r.stderr.split())
    assert r.exit_code == 2 and "identification.model" in err and "not of 'mosaic-30m'" in err, err
    assert not db.exists()


def test_a_missing_or_wrong_camera_network_fails_before_start(tmp_path):
    from cabletrack.camera import CameraModel, cameras_from_plant, write_camera_file
    from cabletrack.plant import load_plant

    db = tmp_path / "run.sqlite"
    cams = cameras_from_plant(load_plant("mosaic-30m"))
    write_camera_file(tmp_path / "network.yaml", cams, extra={"frame": "network"})
    write_camera_file(tmp_path / "three.yaml", cams[:3], extra={"frame": "world"})
    write_camera_file(tmp_path / "intrinsics.yaml", [CameraModel(c.name, c.model, c.width, c.height, c.K, c.dist)
                                                     for c in cams])
    small = [CameraModel(c.name, c.model, c.width // 2, c.height // 2, c.K, c.dist, c.T_C_W) for c in cams]
    write_camera_file(tmp_path / "small.yaml", small, extra={"frame": "world"})
    cases = [("absent.yaml", "does not exist"), ("network.yaml", "network-frame calibration"),
             ("three.yaml", "no calibration of camera(s) ['n-high'"), ("intrinsics.yaml", "have no extrinsics"),
             ("small.yaml", "1224 x 1024 px there")]
    for name, needle in cases:
        cfg = tmp_path / "run.toml"
        cfg.write_text(f'plant = "mosaic-30m"\ncamera_network = "{tmp_path / name}"\n[telemetry]\npath = "{db}"\n'
                       '[web]\nenabled = false\n')
        r = runner.invoke(app, ["run", "--config", str(cfg)])
        err = " ".join(r.stderr.split())
        assert r.exit_code == 2 and "camera_network" in err and needle in err, (name, err)
        assert not db.exists()


def test_replay_of_an_observations_file(tmp_path):
    """A recording of the parked receiver (the twin's true cameras, its true pose): the replayed run
    measures that pose in every cycle (measuring only: no drives) and ends with the recording."""
    import datetime as dt

    import numpy as np

    from cabletrack.exchange.observations import write_observations
    from cabletrack.plant import load_plant
    from cabletrack.runtime.twin import TwinWorld
    from cabletrack.sim.observations import simulate_observations
    from cabletrack.sim.twin import TwinErrors

    t0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
    plant = load_plant("mosaic-30m")
    # a twin without errors: its cameras are the plant's calibration, which the replay measures with
    world = TwinWorld(plant, t0, t0 + dt.timedelta(minutes=1), 5.0, seed=3, errors=TwinErrors.none())
    lines = []
    for k in range(21):  # 1 Hz for 20 s
        o = simulate_observations(world.cameras_true, world.layout, world.T_W_R, world.rng_sensor, noise_px=0.2)
        lines.append(o.__class__(uv=o.uv, sigma_px=o.sigma_px, time=(t0 + dt.timedelta(seconds=k)).isoformat()))
    write_observations(tmp_path / "day.jsonl", lines)
    db = tmp_path / "replay.sqlite"
    (tmp_path / "run.toml").write_text('plant = "mosaic-30m"\nspeed = "max"\n[backend]\nframes = "replay"\n'
                                       'drives = "none"\n[replay]\nframes = "day.jsonl"\n[rates]\nframe_rate_hz = 1.0\n'
                                       '[telemetry]\npath = "replay.sqlite"\n')
    r = runner.invoke(app, ["run", "--config", str(tmp_path / "run.toml"), "--json"])
    assert r.exit_code == 0, r.output
    df = read_cycles(db)
    assert len(df) == 5 and df["time_utc"].iloc[0] == t0 and df["measured_valid"].all()
    assert (df["state"] == "TRACKING").all()
    p = df[["measured_x_m", "measured_y_m", "measured_z_m"]].to_numpy()
    assert np.linalg.norm(p - world.T_W_R[:3, 3], axis=1).max() < 0.005  # the pose it was made from
    assert df["commands_m"].isna().all()

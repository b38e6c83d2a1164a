"""Hardware in the loop, run by tests/runtime/test_hil.py inside ``unshare -n`` (the cameras' addresses
on lo): ``cabletrack twin serve`` (a process: the true plant, its cameras as GigE Vision cameras) and
``cabletrack run --config hil.toml`` (a process: GigE Vision frames -> detection -> pose -> telemetry),
each started here and stopped by its PID; prints one JSON line: the run's outcome, its telemetry
summary and traffic event, the twin's counts.

``python hil_scenario.py CONFIG OUT_DIR`` (CONFIG: a hil.toml; OUT_DIR: telemetry, truth).
Environment: ``HIL_TIMEOUT_S`` (the run's longest wall time), ``HIL_OUTAGE`` (``CAMERA:START_S:DURATION_S``,
given to ``twin serve --outage``: that camera switched off and on again). While the run runs, its
telemetry is read every 0.25 s (SQLite WAL: a reader does not block the writer) and each event's
wall time of first sight is kept: the outage's figures (``outage`` in the JSON) are wall-clock times
against the twin's log of the outage, as an operator watching the telemetry would see them.
"""

from __future__ import annotations

import json
import os
import sqlite3
import threading
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path


class _Watcher(threading.Thread):
    """Reads the telemetry's events and last cycle every ``period_s`` while the run runs: each
    event's wall time (Unix [s]) of first sight, and each cycle's."""

    def __init__(self, path: Path, period_s: float = 0.25):
        super().__init__(name="telemetry watcher", daemon=True)
        self.path, self.period_s = path, period_s
        self.stop = threading.Event()
        self.events: dict[int, float] = {}
        self.cycles: dict[int, float] = {}

    def run(self) -> None:
        while not self.stop.wait(self.period_s):
            if not self.path.exists():
                continue
            try:
                con = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, timeout=0.1)
                try:
                    now = time.time()
                    for (e,) in con.execute("SELECT event FROM events"):
                        self.events.setdefault(int(e), now)
                    (c,) = con.execute("SELECT max(cycle) FROM cycles").fetchone()
                    if c is not None:
                        self.cycles.setdefault(int(c), now)
                finally:
                    con.close()
            except sqlite3.Error:
                pass  # not created yet, or busy: the next read


def _outage(res: dict, ev, watcher: _Watcher) -> dict | None:
    """The outage's figures: the twin's log against the run's events (module docstring)."""
    log = res["twin"].get("outages") or []
    if not log:
        return None
    o = log[0]
    cam = o["camera"]
    tr = ev[ev["kind"] == "transition"]
    hold = tr[(tr["to_state"] == "HOLD") & tr["reason"].str.contains(f"camera {cam}", regex=False)]
    out = {"twin": o, "camera": cam, "gige": (res["traffic"] or {}).get("cameras", {}).get(cam),
           "hold_events": hold[["event", "time_utc", "reason"]].astype(str).to_dict("records")}
    if len(hold):
        h = hold.iloc[0]
        after = tr[(tr["event"] > h["event"]) & (tr["to_state"] == "TRACKING")]
        seen_h = watcher.events.get(int(h["event"]))
        out["hold_reason"] = h["reason"]
        out["time_to_hold_s"] = None if seen_h is None else seen_h - o["down"]
        if len(after):
            t = after.iloc[0]
            seen_t = watcher.events.get(int(t["event"]))
            out["tracking_again_reason"] = t["reason"]
            out["hold_run_s"] = (t["time_utc"] - h["time_utc"]).total_seconds()
            out["tracking_after_return_s"] = None if seen_t is None or o["up"] is None else seen_t - o["up"]
            out["states_between"] = tr[(tr["event"] > h["event"]) & (tr["event"] < t["event"])]["to_state"].tolist()
    if o.get("up") is not None and o.get("first_frame") is not None:
        out["first_frame_after_return_s"] = o["first_frame"] - o["up"]  # the run reconnected and triggered it
    return out


def _settled(df, ev, truth, settle_cycles: int = 3) -> dict:
    """The true position error [m] as ``telemetry summary`` counts it (TRACKING, not slewing; the
    pose each command reached is the next cycle's truth), per cycle, and its figures without the
    first ``settle_cycles`` cycles after the slew from the stow ended (the controller settling on
    the first measurements: 20 to 70 mm, the figure that varies from run to run)."""
    import numpy as np

    from cabletrack.runtime.summary import _poses, _slewing

    p = df[["cycle"]].merge(truth, on="cycle", how="left")[["x_m", "y_m", "z_m"]].to_numpy(float)
    p = np.vstack([p[1:], np.full((1, 3), np.nan)])
    pt, _ = _poses(df, "target")
    track = (df["state"] == "TRACKING").to_numpy() & ~_slewing(df, ev) & np.isfinite(pt).all(1) & np.isfinite(p).all(1)
    err = np.linalg.norm(p - pt, axis=1)
    on = ev[(ev["kind"] == "on-target") & ev["cycle"].notna()]["cycle"]
    first = int(on.iloc[0]) if len(on) else 0
    settled = track & (df["cycle"].to_numpy() >= first + settle_cycles)
    e = err[settled]
    return {"per_cycle_m": [None if not t else round(float(x), 4) for t, x in zip(track, err)],
            "on_target_cycle": first, "cycles": int(settled.sum()),
            "p95_m": float(np.percentile(e, 95)) if e.size else None, "max_m": float(e.max()) if e.size else None}


def main(config: str, out: str) -> dict:
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    # the configuration in the output folder: its relative paths (the truth file) land there
    text = Path(config).read_text()
    config = str(out_dir / "hil.toml")
    Path(config).write_text(text)
    cfg = tomllib.loads(text)
    cams = ",".join(c["name"] for c in cfg["gige"]["cameras"])
    py = [sys.executable, "-X", "faulthandler", "-m", "cabletrack"]
    twin = subprocess.Popen(py + ["twin", "serve", "--plant", cfg["plant"], "--speed", str(cfg["speed"]),
                                  "--start", cfg["start_utc"].isoformat(), "--cameras", cams, "--hours", "1",
                                  "--truth", str(out_dir / cfg["gige"]["twin_truth"])]
                            + (["--outage", os.environ["HIL_OUTAGE"]] if os.environ.get("HIL_OUTAGE") else [])
                            + (["--canopen", f"{cfg['canopen']['interface']}:{cfg['canopen']['channel']}"]
                               if cfg.get("backend", {}).get("drives") == "canopen" else []),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = None
    watcher = _Watcher(out_dir / "hil.sqlite")
    try:
        ready = json.loads(twin.stdout.readline() or "{}")
        assert ready.get("ready"), twin.stderr.read()
        run = subprocess.Popen(py + ["run", "--config", config, "--telemetry", str(out_dir / "hil.sqlite"), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        run_started = time.time()
        watcher.start()
        try:
            rout, rerr = run.communicate(timeout=float(os.environ.get("HIL_TIMEOUT_S", "600")))
        except subprocess.TimeoutExpired:
            run.send_signal(signal.SIGABRT)  # faulthandler: every thread's stack on stderr
            rout, rerr = run.communicate(timeout=30)
            raise AssertionError(f"the run did not end in time: {rerr[-6000:]}") from None
        assert run.returncode == 0, rerr[-3000:]
    finally:
        watcher.stop.set()
        if run is not None and run.poll() is None:
            run.kill()
            run.wait()
        twin.send_signal(signal.SIGTERM)
        tout, terr = twin.communicate(timeout=30)
    from cabletrack.runtime.summary import summarize
    from cabletrack.runtime.telemetry import read_cycles, read_events

    ev = read_events(out_dir / "hil.sqlite")
    traffic = ev[ev["kind"] == "traffic"]
    df = read_cycles(out_dir / "hil.sqlite")
    lat = {}
    for k in ("detection", "frames", "grouping", "pose", "state", "control", "drives", "cycle"):
        import numpy as np

        x = np.array([d.get(k, np.nan) for d in df["latency_s"]], float)
        lat[k] = [float(np.nanpercentile(x, 50)), float(np.nanpercentile(x, 99))] if np.isfinite(x).any() else None
    from cabletrack.runtime.telemetry import read_truth

    import numpy as np

    truth = read_truth(out_dir / "hil.sqlite")
    tr = df[["cycle"]].merge(truth, on="cycle", how="left")[["x_m", "y_m", "z_m"]].to_numpy(float)
    seen = np.vstack([np.full((1, 3), np.nan), tr[:-1]])  # the frames were taken before the cycle's command
    valid = df["measured_valid"].fillna(False).to_numpy(bool)
    pm = np.array(df[["measured_x_m", "measured_y_m", "measured_z_m"]].to_numpy(float))
    pm[~valid] = np.nan
    me = np.linalg.norm(pm - seen, axis=1)
    me = me[np.isfinite(me)]
    meas = {"n_valid": int(valid.sum()), "n": len(df),
            "p50_m": float(np.percentile(me, 50)) if me.size else None,
            "p95_m": float(np.percentile(me, 95)) if me.size else None, "max_m": float(me.max()) if me.size else None}
    res = {"run": json.loads(rout), "summary": summarize(out_dir / "hil.sqlite"), "measured_vs_truth": meas,
           "traffic": json.loads(traffic.iloc[-1]["reason"]) if len(traffic) else None,
           "twin": json.loads(tout.strip().splitlines()[-1]), "latency_p50_p99_s": lat,
           "states": df["state"].value_counts().to_dict(), "twin_ready": ready,
           # wall times after the twin's time 0: the run started, its first cycle was seen
           "run_started_after_twin_s": run_started - ready["unix"],
           "first_cycle_seen_after_twin_s": (watcher.cycles[min(watcher.cycles)] - ready["unix"]
                                             if watcher.cycles else None)}
    res["outage"] = _outage(res, ev, watcher)
    res["true_settled"] = _settled(df, ev, truth)
    res["state_sequence"] = [[int(r.cycle), r.state, str(r.measured_valid)] for r in df.itertuples()]
    return res


if __name__ == "__main__":
    t0 = time.monotonic()
    res = main(sys.argv[1], sys.argv[2])
    res["wall_s"] = time.monotonic() - t0
    print(json.dumps(res, default=str))

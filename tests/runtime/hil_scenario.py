"""Hardware in the loop, run by tests/runtime/test_hil.py inside ``unshare -n`` (the cameras' addresses
on lo): ``cabletrack twin serve`` (a process: the true plant, its cameras as GigE Vision cameras) and
``cabletrack run --config hil.toml`` (a process: GigE Vision frames -> detection -> pose -> telemetry),
each started here and stopped by its PID; prints one JSON line: the run's outcome, its telemetry
summary and traffic event, the twin's counts.

``python hil_scenario.py CONFIG OUT_DIR [SECONDS]`` (CONFIG: a hil.toml; OUT_DIR: telemetry, truth).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path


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
                            + (["--canopen", f"{cfg['canopen']['interface']}:{cfg['canopen']['channel']}"]
                               if cfg.get("backend", {}).get("drives") == "canopen" else []),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = None
    try:
        ready = json.loads(twin.stdout.readline() or "{}")
        assert ready.get("ready"), twin.stderr.read()
        run = subprocess.Popen(py + ["run", "--config", config, "--telemetry", str(out_dir / "hil.sqlite"), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            rout, rerr = run.communicate(timeout=float(os.environ.get("HIL_TIMEOUT_S", "600")))
        except subprocess.TimeoutExpired:
            run.send_signal(signal.SIGABRT)  # faulthandler: every thread's stack on stderr
            rout, rerr = run.communicate(timeout=30)
            raise AssertionError(f"the run did not end in time: {rerr[-6000:]}") from None
        assert run.returncode == 0, rerr[-3000:]
    finally:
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
    return {"run": json.loads(rout), "summary": summarize(out_dir / "hil.sqlite"), "measured_vs_truth": meas,
            "traffic": json.loads(traffic.iloc[-1]["reason"]) if len(traffic) else None,
            "twin": json.loads(tout.strip().splitlines()[-1]), "latency_p50_p99_s": lat,
            "states": df["state"].value_counts().to_dict(), "twin_ready": ready}


if __name__ == "__main__":
    t0 = time.monotonic()
    res = main(sys.argv[1], sys.argv[2])
    res["wall_s"] = time.monotonic() - t0
    print(json.dumps(res, default=str))

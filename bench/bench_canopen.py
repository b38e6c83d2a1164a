"""The CANopen drives' traffic and latency per control period: a Cycle on mosaic-30m tracking at
noon with CiA402Drives over a serial bus (socat PTY pair) to the twin's drives in a process; the
frames per period by service, the bits on the wire (worst-case stuffing) and the bus load they make
at 500 kbit/s and 1 Mbit/s, the drives stage's wall time; baseline: the same cycle with the
in-process TwinDrives (no bus).

Run alone: ``PYTHONPATH=src python bench/run.py canopen``."""

from __future__ import annotations

import datetime as dt
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

START = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
CYCLES = 12


class _Tee:
    """CANopen drives whose set-points also move a local copy of the twin's plant (the frames' world)."""

    def __init__(self, drives, local):
        self.drives, self.local, self.cables = drives, local, drives.cables

    def command(self, t, lengths_m):
        n = self.drives.rounds
        self.drives.command(t, lengths_m)
        if self.drives.rounds > n:
            self.local.command(t, lengths_m)

    def feedback(self):
        return self.drives.feedback()

    def close(self):
        self.drives.close()


def _cycle(cfg, plant, drives_factory, db):
    from cabletrack.runtime.backends import SourceClock
    from cabletrack.runtime.cycle import Backends, Cycle
    from cabletrack.runtime.states import Command
    from cabletrack.runtime.telemetry import TelemetryWriter
    from cabletrack.runtime.twin import TwinDrives, TwinFrames, TwinWeather, TwinWorld

    clock = SourceClock(cfg.start_utc - dt.timedelta(minutes=5))
    world = TwinWorld(plant, cfg.start_utc, cfg.end_utc, cfg.rates.control_period_s)
    local = TwinDrives(world, clock)
    drives = drives_factory(clock, local)
    writer = TelemetryWriter(db, cables=drives.cables)
    cycle = Cycle(cfg, plant, Backends(TwinFrames(world, cfg.cameras, 1.0), drives, TwinWeather(world), clock), writer)
    cycle.commission()
    lat, per = [], []
    inner = getattr(drives, "drives", None)
    for k in range(CYCLES):
        before = inner.traffic() if inner is not None else None
        w0 = time.perf_counter()
        cycle.step(Command.TRACK if k == 0 else None)
        lat.append(time.perf_counter() - w0)
        if inner is not None:
            after = inner.traffic()
            per.append({side: {s: after[side].get(s, 0) - before[side].get(s, 0) for s in after[side]}
                        for side in ("tx", "rx")} | {"bits": after["bits"] - before["bits"]})
        assert cycle.machine.state.value == "TRACKING", cycle.machine.state
    writer.close()
    drives.close()
    return lat, per


def run() -> dict:
    from cabletrack.runtime.canopen import CiA402Drives
    from cabletrack.runtime.config import resolve, run_config_from_dict

    src = Path(__file__).resolve().parents[1] / "src"
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        socat = subprocess.Popen(["socat", f"PTY,link={d}/drv,raw,echo=0", f"PTY,link={d}/mst,raw,echo=0"])
        twin = None
        try:
            while not ((d / "drv").exists() and (d / "mst").exists()):
                time.sleep(0.02)
            twin = subprocess.Popen([sys.executable, "-m", "cabletrack.runtime.canopen.twin", "--plant", "mosaic-30m",
                                     "--interface", "serial", "--channel", str(d / "drv"), "--start",
                                     (START - dt.timedelta(minutes=5)).isoformat(), "--hours", "2"],
                                    stdout=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=str(src)))
            assert select.select([twin.stdout], [], [], 120)[0]
            json.loads(twin.stdout.readline())
            cfg, plant = resolve(run_config_from_dict({
                "plant": "mosaic-30m", "speed": "max", "start_utc": START.isoformat(),
                "end_utc": (START + dt.timedelta(hours=1)).isoformat(), "backend": {"drives": "canopen"},
                "rates": {"frame_rate_hz": 1.0}, "canopen": {"interface": "serial", "channel": str(d / "mst"),
                                                             "twin": True}}))
            lat_can, per = _cycle(cfg, plant, lambda clock, local: _Tee(CiA402Drives(cfg.canopen, plant, clock), local),
                                  d / "can.sqlite")
            lat_twin, _ = _cycle(cfg, plant, lambda clock, local: local, d / "twin.sqlite")
        finally:
            for p in (twin, socat):
                if p is not None and p.poll() is None:
                    p.terminate()
                    p.wait(timeout=10)
    frames = [sum(p["tx"].values()) + sum(p["rx"].values()) for p in per]
    bits = [p["bits"] for p in per]
    services = sorted({s for p in per for side in ("tx", "rx") for s in p[side]})
    mean = {s: float(np.mean([p["tx"].get(s, 0) + p["rx"].get(s, 0) for p in per])) for s in services}
    return {"cycles": CYCLES, "period_s": cfg.rates.control_period_s,
            "frames_per_period_mean": float(np.mean(frames)), "frames_per_period_max": int(max(frames)),
            "frames_per_period_by_service_mean": mean,
            "bits_per_period_max": int(max(bits)),
            "bus_load_at_500k_max": max(bits) / 500e3 / cfg.rates.control_period_s,
            "bus_time_per_period_at_500k_ms_max": max(bits) / 500e3 * 1e3,
            "cycle_wall_s_p50": {"canopen": float(np.median(lat_can)), "baseline_in_process_twin": float(np.median(lat_twin))},
            "note": "heartbeats are wall-time traffic (10 Hz per drive at heartbeat_ms = 100): at --speed max a "
                    "period lasts a fraction of a second, so their count per period is the wall's, not 5 s worth"}

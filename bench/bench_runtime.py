"""The runtime's cycle on the twin, fast mode: its rates and its latency per stage against its budget.

Ours: ``runtime.cycle.Cycle`` over the twin backends (mosaic-30m, noon of June 21, all 8 cameras at
the run configuration's frame rate, 10 Hz, the servo drives) on a ``SourceClock`` (as fast as the
sources: the figure is the work per cycle, not the wall clock's pacing), for 10 minutes of run time.
Reported: cycles per wall second and the speed over real time; the frame rate held (frames
received per camera per second of run time, against the cameras' rate); latency per stage (frames:
the twin's own synthesis of every camera's blobs; grouping; pose; state; control; drives: the twin's
true-plant equilibria; cycle; telemetry: the previous row's write), p50 / p99 [ms].
Baseline, in the same run: the budget, the control period: at real speed a cycle must fit in it
(``cycle_p99_fraction_of_period``), and the 1 Hz frame rate's cycle for comparison (the frames
stage scales with the frame rate).
"""

from __future__ import annotations

import datetime as dt
import tempfile
from pathlib import Path

import numpy as np

START = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def _run(frame_rate_hz: float, minutes: float) -> dict:
    from cabletrack.runtime.backends import SourceClock
    from cabletrack.runtime.config import default_config, resolve
    from cabletrack.runtime.cycle import Backends, Cycle
    from cabletrack.runtime.telemetry import TelemetryWriter, read_cycles
    from cabletrack.runtime.twin import twin_backends

    cfg = default_config("mosaic-30m", "twin", start_utc=START, end_utc=START + dt.timedelta(minutes=minutes),
                         speed="max")
    cfg = cfg.model_copy(update={"rates": cfg.rates.model_copy(update={"frame_rate_hz": frame_rate_hz})})
    cfg, plant = resolve(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "bench.sqlite"
        clock = SourceClock(START - dt.timedelta(minutes=5))
        frames, drives, weather, world = twin_backends(cfg, plant, clock)
        writer = TelemetryWriter(db, cables=drives.cables)
        cycle = Cycle(cfg, plant, Backends(frames, drives, weather, clock, world.truth), writer)
        out = cycle.run()
        writer.close()
        df = read_cycles(db)
    period = float(cfg.rates.control_period_s)
    lat = {}
    for stage in dict.fromkeys(k for d in df["latency_s"] for k in d):
        x = np.array([d.get(stage, np.nan) for d in df["latency_s"]], float)[1:]  # the first cycle warms up
        lat[stage] = {"p50_ms": round(1e3 * float(np.nanpercentile(x, 50)), 2),
                      "p99_ms": round(1e3 * float(np.nanpercentile(x, 99)), 2)}
    held = {c: n / out.run_s for c, n in cycle._cam_frames.items()}
    return {"cameras": len(cfg.cameras), "frame_rate_hz": frame_rate_hz, "control_period_s": period,
            "cycles": out.cycles, "run_s": out.run_s, "wall_s": round(out.wall_s, 2),
            "cycles_per_wall_s": round(out.cycles / out.wall_s, 2), "speed_x_real_time": round(out.speed, 1),
            "frame_rate_held_hz": {"min": round(min(held.values()), 3), "max": round(max(held.values()), 3)},
            "states": {s: int(n) for s, n in df["state"].value_counts().items()},
            "latency": lat, "twin_settles_per_cycle": round(drives.settles / max(out.cycles, 1), 2),
            "cycle_p99_fraction_of_period": round(lat["cycle"]["p99_ms"] / 1e3 / period, 4)}


def run() -> dict:
    ours = _run(10.0, 10.0)
    base = _run(1.0, 5.0)
    return {"ours_10hz_8_cameras": ours, "baseline_budget_control_period_s": ours["control_period_s"],
            "baseline_1hz_8_cameras": base,
            "real_time_headroom_10hz": round(1.0 / ours["cycle_p99_fraction_of_period"], 1)}

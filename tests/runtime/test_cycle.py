"""The runtime's cycle on the twin: a 10-minute noon run gives the same tracking error as `simulate`
(run_day on the same window and seed) and a valid telemetry database; a camera that stops sending
gives HOLD, then the resume; a stop request brings the receiver to the configured safe state."""

from __future__ import annotations

import datetime as dt
import sqlite3

import numpy as np
import pandas as pd
import pytest

from cabletrack.runtime.backends import SourceClock
from cabletrack.runtime.config import default_config, resolve
from cabletrack.runtime.cycle import Backends, Cycle
from cabletrack.runtime.summary import summarize
from cabletrack.runtime.telemetry import TelemetryWriter, read_cycles, read_events, read_truth
from cabletrack.runtime.twin import twin_backends

START = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def make_run(path, minutes: float, *, frame_rate_hz: float = 1.0, safe_state: str = "STOW", seed: int = 0):
    cfg = default_config("mosaic-30m", "twin", start_utc=START, end_utc=START + dt.timedelta(minutes=minutes),
                         speed="max")
    cfg = cfg.model_copy(update={"rates": cfg.rates.model_copy(update={"frame_rate_hz": frame_rate_hz}),
                                 "states": cfg.states.model_copy(update={"safe_state": safe_state})})
    cfg, plant = resolve(cfg)
    clock = SourceClock(START - dt.timedelta(minutes=5))
    frames, drives, weather, world = twin_backends(cfg, plant, clock, seed=seed)
    writer = TelemetryWriter(path, cables=drives.cables)
    cycle = Cycle(cfg, plant, Backends(frames, drives, weather, clock, world.truth), writer)
    return cycle, frames, writer


@pytest.fixture(scope="module")
def noon(tmp_path_factory):
    db = tmp_path_factory.mktemp("cycle") / "run.sqlite"
    cycle, _, writer = make_run(db, 10)
    out = cycle.run()
    writer.close()
    return db, out


def test_noon_run_matches_simulate(noon):
    from cabletrack.plant import load_plant
    from cabletrack.sim.runner import run_day

    db, out = noon
    assert out.cycles == 121 and out.state == "TRACKING" and not out.stopped
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
    df, truth = read_cycles(db), read_truth(db)
    assert len(truth) == len(df) == 121 and (df["state"] == "TRACKING").all()
    times = df["time_utc"].diff().dt.total_seconds().to_numpy()[1:]
    np.testing.assert_allclose(times, 5.0)  # the control period, from the frames' clock
    assert {"frames", "grouping", "pose", "state", "control", "drives", "cycle", "telemetry"} <= set(df["latency_s"][0])
    s = summarize(db)["true"]
    # the independent truth: simulate's own loop on the same window and seed
    ref = run_day(load_plant("mosaic-30m"), start=pd.Timestamp(START), duration_s=600, seed=0).summary()
    # the pose the last command reached is the next cycle's truth, which a run's last cycle has not
    assert s["tracking_cycles"] == ref["tracking_steps"] - 1
    assert s["position_error_p50_m"] == pytest.approx(ref["position_error_p50_m"], rel=0.10)
    # simulate's winches reach each command at once, the twin's servos with their lag and
    # acceleration limit: the transient after the slew from the stow, which is this window's p95,
    # differs (the noon hour's p95, docs/runtime.md, is within 10 %)
    assert s["position_error_p95_m"] == pytest.approx(ref["position_error_p95_m"], rel=0.25)
    assert s["measurement_error_p95_m"] < 0.01


def test_camera_stops_then_resumes(tmp_path):
    cycle, frames, writer = make_run(tmp_path / "cam.sqlite", 3)
    frames.silence("n-low", START + dt.timedelta(seconds=60), START + dt.timedelta(seconds=90))
    cycle.run()
    writer.close()
    ev = read_events(tmp_path / "cam.sqlite")
    tr = ev[ev["kind"] == "transition"]
    assert list(zip(tr["from_state"], tr["to_state"])) == [("IDLE", "TRACKING"), ("TRACKING", "HOLD"),
                                                           ("HOLD", "TRACKING")]
    hold, back = tr.iloc[1], tr.iloc[2]
    assert "camera n-low" in hold["reason"]
    # lost after 3 frame periods (1 Hz) without a frame, seen at the next 5 s cycle; back with its frames
    t_hold = (hold["time_utc"] - pd.Timestamp(START)).total_seconds()
    t_back = (back["time_utc"] - pd.Timestamp(START)).total_seconds()
    assert 63 <= t_hold <= 65 and 90 <= t_back <= 95
    df = read_cycles(tmp_path / "cam.sqlite")
    held = df[df["state"] == "HOLD"]
    assert len(held) == (t_back - t_hold) / 5


@pytest.mark.parametrize("safe", ["STOW", "HOLD"])
def test_stop_request_reaches_the_safe_state(tmp_path, safe):
    from cabletrack.control.safety import stow_pose
    from cabletrack.plant import load_plant

    db = tmp_path / f"{safe}.sqlite"
    cycle, _, writer = make_run(db, 60, safe_state=safe)
    orig = cycle.step

    def step(command=None):  # the "signal" arrives during the 6th cycle
        if cycle.cycles == 5:
            cycle.request_stop("SIGTERM")
        return orig(command)

    cycle.step = step
    out = cycle.run()
    writer.close()
    ev = read_events(db)
    last = ev.iloc[-1]
    assert out.stopped and last["kind"] == "shutdown" and last["to_state"] == safe and "SIGTERM" in last["reason"]
    df = read_cycles(db)
    if safe == "STOW":
        assert out.state == "STOW" and df["state"].iloc[-1] == "STOW"
        # the true receiver parks at the stow pose (to within the twin's plant errors) once the
        # drives, which keep the last set-point after the service stops, have reached it
        drives = cycle.b.drives
        drives.advance(cycle.last_time + dt.timedelta(seconds=30))
        p = drives.world.T_W_R[:3, 3]
        assert np.linalg.norm(p - stow_pose(load_plant("mosaic-30m"))[:3, 3]) < 0.1
    else:
        assert len(df) == 6  # no cycle after the stop: the drives keep the last set-points


def _measurement_error_p50(path) -> float:
    """Median distance of the measured pose from the truth its frames saw (TRACKING cycles)."""
    df, truth = read_cycles(path), read_truth(path)
    d = df.merge(truth, on="cycle")
    d = d[d["state"] == "TRACKING"]
    e = d[["measured_x_m", "measured_y_m", "measured_z_m"]].to_numpy() - d[["x_m", "y_m", "z_m"]].to_numpy()
    return float(np.median(np.linalg.norm(e, axis=1)))


def test_the_pose_is_measured_with_the_camera_network_file(tmp_path):
    """``camera_network``: the twin's true cameras written as the calibration remove the design
    cameras' errors (3 mm, 0.1 mrad): the measurement falls to the pixel noise's error."""
    from cabletrack.camera import write_camera_file

    def run(path, network=None):
        cfg = default_config("mosaic-30m", "twin", start_utc=START, end_utc=START + dt.timedelta(minutes=4),
                             speed="max")
        cfg = cfg.model_copy(update={"rates": cfg.rates.model_copy(update={"frame_rate_hz": 0.2}),
                                     "camera_network": network})
        cfg, plant = resolve(cfg)
        clock = SourceClock(START - dt.timedelta(minutes=5))
        frames, drives, weather, world = twin_backends(cfg, plant, clock, seed=0)
        if network is not None:
            write_camera_file(network, world.cameras_true, extra={"frame": "world"})
        writer = TelemetryWriter(path, cables=drives.cables)
        try:
            Cycle(cfg, plant, Backends(frames, drives, weather, clock, world.truth), writer).run()
        finally:
            frames.close()
            writer.close()
        return _measurement_error_p50(path)

    design = run(tmp_path / "design.sqlite")
    network = tmp_path / "network.yaml"
    from cabletrack.camera import cameras_from_plant

    write_camera_file(network, cameras_from_plant(resolve(default_config("mosaic-30m", "twin", start_utc=START))[1]),
                      extra={"frame": "world"})  # resolve checks the file before the twin writes the truth in it
    true = run(tmp_path / "true.sqlite", str(network))
    assert design > 2e-3 and true < 1e-3, (design, true)
    print(f"measurement error p50: design cameras {design * 1e3:.2f} mm, the true ones {true * 1e3:.2f} mm")


def test_the_controller_runs_the_identified_model_of_the_file(tmp_path):
    """``[identification] model`` (`run --model id.json`): with the twin's own robot in the file (its
    true exits, EA, mass, offsets, drums: sim.identification.parameters_of), the correction the
    closed loop holds after 10 minutes at noon is what no robot parameter holds (the cameras' bias,
    the wind, the cables' heat), a fraction of the one it must hold with the plant file's model
    (measured 2026-12-22: 11.1 against 37.2 mm)."""
    import json

    from cabletrack.cdpr.identification_file import identification_record
    from cabletrack.cdpr.identify import Identification, parameter_names
    from cabletrack.cli.common import _jsonable
    from cabletrack.sim.identification import parameters_of

    def correction_mm(path, model=None):
        cfg = default_config("mosaic-30m", "twin", start_utc=START, end_utc=START + dt.timedelta(minutes=10),
                             speed="max")
        cfg = cfg.model_copy(update={"rates": cfg.rates.model_copy(update={"frame_rate_hz": 1.0}),
                                     "identification": cfg.identification.model_copy(update={"model": model})})
        cfg, plant = resolve(cfg)
        clock = SourceClock(START - dt.timedelta(minutes=5))
        frames, drives, weather, world = twin_backends(cfg, plant, clock, seed=0)
        if model is None:  # the nominal run writes the twin's (seed 0) robot for the identified run
            names, units = parameter_names(plant)
            n = len(names)
            ident = Identification(names, units, parameters_of(plant, world.true, "rigid"), 1e-8 * np.eye(n),
                                   np.full(n, 1e-4), np.ones(n), np.zeros(0), [], {})
            (tmp_path / "id.json").write_text(json.dumps(_jsonable(identification_record(plant, ident, "catenary",
                                                                                         "rigid"))))
        writer = TelemetryWriter(path, cables=drives.cables)
        try:
            cycle = Cycle(cfg, plant, Backends(frames, drives, weather, clock, world.truth), writer)
            cycle.run()
        finally:
            frames.close()
            writer.close()
        return 1e3 * float(np.linalg.norm(cycle.ctrl.c[:3]))

    nominal = correction_mm(tmp_path / "nominal.sqlite")
    identified = correction_mm(tmp_path / "identified.sqlite", str(tmp_path / "id.json"))
    assert nominal > 20 and identified < 0.5 * nominal, (nominal, identified)

"""The run summary from a telemetry database with known contents: every figure against the value
computed directly from the numbers that were written."""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cabletrack.runtime.states import Event
from cabletrack.runtime.summary import summarize
from cabletrack.runtime.telemetry import CycleRecord, TelemetryWriter

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def test_summary_of_a_known_run(tmp_path):
    rng = np.random.default_rng(3)
    db = tmp_path / "t.sqlite"
    n = 41
    states = ["TRACKING"] * 20 + ["HOLD"] * 15 + ["STOW"] * 6
    dist = rng.uniform(0, 0.05, n)  # measured - target [m]
    ang = rng.uniform(0, 0.01, n)  # axis deviation [rad]
    valid = np.ones(n, bool)
    valid[20:35] = False
    sigma = rng.uniform(0.002, 0.01, n)
    lat = rng.uniform(0.001, 0.02, n)
    with TelemetryWriter(db, cables=["a", "b"]) as w:
        for k in range(n):
            Tt = np.eye(4)
            Tt[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix()
            Tt[:3, 3] = rng.normal(0, 5, 3)
            u = rng.normal(size=3)
            Tm = np.eye(4)
            axis_perp = np.cross(Tt[:3, 2], rng.normal(size=3))  # tilt the axis by exactly ang[k]
            Tm[:3, :3] = Rotation.from_rotvec(ang[k] * axis_perp / np.linalg.norm(axis_perp)).as_matrix() @ Tt[:3, :3]
            Tm[:3, 3] = Tt[:3, 3] + dist[k] * u / np.linalg.norm(u)
            cov = np.diag([1e-6] * 3 + [sigma[k] ** 2] * 3)
            w.write_cycle(CycleRecord(T0 + dt.timedelta(seconds=0.5 * k), states[k], target_T_W_R=Tt,
                                      measured_T_W_R=Tm, measured_valid=bool(valid[k]), measured_covariance=cov,
                                      commands_m=np.ones(2), latency_s={"pose": lat[k], "control": 0.001}))
        w.write_event(Event(T0 + dt.timedelta(seconds=10), "transition", "TRACKING", "HOLD", "pose"))
        w.write_event(Event(T0 + dt.timedelta(seconds=17.5), "transition", "HOLD", "STOW", "timeout"))
        w.write_event(Event(T0 + dt.timedelta(seconds=18), "refused", "STOW", "STOW", "idle"))
    s = summarize(db)
    assert s["cycles"] == n and s["duration_s"] == pytest.approx(20.0) and s["cycle_rate_hz"] == pytest.approx(2.0)
    assert s["cycle_interval_p50_s"] == pytest.approx(0.5) and s["start_utc"] == T0.isoformat()
    assert s["state_seconds"] == pytest.approx({"TRACKING": 10.0, "HOLD": 7.5, "STOW": 2.5})
    assert s["state_fraction"]["HOLD"] == pytest.approx(7.5 / 20)
    assert s["measurement_valid_fraction"] == pytest.approx(26 / 41)
    assert s["measured_position_deviation_p95_m"] == pytest.approx(np.percentile(dist[valid], 95), abs=1e-12)
    assert s["measured_position_deviation_max_m"] == pytest.approx(dist[valid].max(), abs=1e-12)
    assert s["measured_axis_deviation_p95_rad"] == pytest.approx(np.percentile(ang[valid], 95), abs=1e-9)
    assert s["position_sigma_p95_m"] == pytest.approx(np.percentile(math.sqrt(3) * sigma[valid], 95))
    assert s["latency_s"]["pose"]["p99"] == pytest.approx(np.percentile(lat, 99))
    assert s["latency_s"]["control"] == pytest.approx({"p50": 0.001, "p99": 0.001, "max": 0.001})
    assert s["events"] == {"refused": 1, "transition": 2}
    assert s["transitions"] == {"HOLD -> STOW": 1, "TRACKING -> HOLD": 1}


def test_summary_of_an_empty_database(tmp_path):
    db = tmp_path / "t.sqlite"
    TelemetryWriter(db).close()
    s = summarize(db)
    assert s["cycles"] == 0 and s["events"] == {} and s["transitions"] == {}

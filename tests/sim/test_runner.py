"""The day loop on short windows (30 min at 30 s steps): closed vs open loop, limit cases, faults."""

import numpy as np
import pandas as pd
import pytest

from cabletrack.sim.faults import Fault
from cabletrack.sim.runner import run_day
from cabletrack.sim.twin import TwinErrors, WindSpec

START = pd.Timestamp("2026-06-21 11:30", tz="UTC")


@pytest.fixture(scope="module")
def pair(mosaic):
    kw = dict(step_s=30.0, start=START, duration_s=1800, seed=4)
    return run_day(mosaic, closed_loop=True, **kw), run_day(mosaic, closed_loop=False, **kw)


def test_closed_loop_beats_the_open_loop_on_the_same_seed(pair):
    closed, opened = pair
    # same seed: the same wind and the same true plant
    assert np.array_equal(closed.arrays["wind_m_s"], opened.arrays["wind_m_s"])
    assert closed.twin == opened.twin
    sc, so = closed.summary(), opened.summary()
    assert sc["tracking_steps"] > 40
    assert sc["position_error_p95_m"] <= 0.040
    assert sc["position_error_p50_m"] < so["position_error_p50_m"]
    assert sc["measurement_error_p95_m"] <= 0.010
    assert not sc["left_safe_set"] and not so["left_safe_set"]


def test_measurement_error_is_the_distance_to_the_truth(pair):
    a = pair[0].arrays
    ok = a["meas_valid"]
    d = np.linalg.norm(a["meas_center_m"][ok] - a["true_center_m"][ok], axis=1)
    assert np.allclose(d, a["measurement_error_m"][ok])
    trk = a["mode"] == "track"
    e = np.linalg.norm(a["true_center_m"][trk] - a["target_center_m"][trk], axis=1)
    assert np.allclose(e, a["position_error_m"][trk])


def test_exact_twin_in_calm_air_tracks_open_loop(mosaic):
    """Limit case: no model errors, no wind: the open loop lands on the target."""
    r = run_day(mosaic, step_s=30.0, start=START, duration_s=600, seed=1, closed_loop=False,
                errors=TwinErrors.none(), wind=WindSpec(mean_m_s=0.0))
    s = r.summary()
    assert s["tracking_steps"] > 5
    assert s["position_error_max_m"] < 1e-4
    assert s["axis_error_p95_rad"] < 1e-5


def test_faults_the_run_goes_on_and_stays_safe(mosaic):
    faults = [Fault("camera-lost", 120, 600, camera=mosaic.cameras[0].name),
              Fault("bad-measurements", 300, 90, offset_m=0.5),
              Fault("led-dead", 400, float("inf"), led_id=3),
              Fault("gust", 900, 120, speed_m_s=1.4 * mosaic.site.design_wind_m_s)]
    r = run_day(mosaic, step_s=30.0, start=START, duration_s=1800, seed=2, faults=faults)
    kinds = [e.kind for e in r.events]
    assert r.finished and len(r.arrays["t_s"]) == 61
    for k in ("fault-camera-lost", "fault-bad-measurements", "fault-led-dead", "fault-gust", "stow-wind",
              "measurement-missing"):
        assert k in kinds, k
    a = r.arrays
    assert a["safe"].all()
    # during the burst the loop never used a bad pose
    assert not np.any(a["meas_bad"][1:] & a["meas_used"][1:] & a["meas_bad"][:-1])
    # stowed during the gust
    gust = (a["t_s"] >= 930) & (a["t_s"] < 1020)
    assert np.all(a["mode"][gust] == "stow")


def test_a_run_needs_a_time(mosaic):
    with pytest.raises(ValueError, match="date or a start"):
        run_day(mosaic)

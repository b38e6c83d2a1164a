"""The day loop on short windows (30 min at 30 s steps, straight cables; a few steps with the default
catenary): closed vs open loop, limit cases, faults."""

import numpy as np
import pandas as pd
import pytest

from cabletrack.sim.faults import Fault
from cabletrack.sim.runner import run_day
from cabletrack.sim.twin import TwinErrors, WindSpec

START = pd.Timestamp("2026-06-21 11:30", tz="UTC")


@pytest.fixture(scope="module")
def pair(mosaic):
    kw = dict(step_s=30.0, start=START, duration_s=1800, seed=4, kinematics="straight")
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
                errors=TwinErrors.none(), wind=WindSpec(mean_m_s=0.0), kinematics="straight")
    s = r.summary()
    assert s["tracking_steps"] > 5
    assert s["position_error_max_m"] < 1e-4
    assert s["axis_error_p95_rad"] < 1e-5


def test_faults_the_run_goes_on_and_stays_safe(mosaic):
    faults = [Fault("camera-lost", 120, 600, camera=mosaic.cameras[0].name),
              Fault("bad-measurements", 300, 90, offset_m=0.5),
              Fault("led-dead", 400, float("inf"), led_id=3),
              Fault("gust", 900, 120, speed_m_s=1.4 * mosaic.site.design_wind_m_s)]
    r = run_day(mosaic, step_s=30.0, start=START, duration_s=1800, seed=2, faults=faults, kinematics="straight")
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


def test_catenary_default_exact_twin_in_calm_air_lands_open_loop(mosaic):
    """The default cable model (catenary, for the controller and the true plant): with no model errors
    and no wind, the open loop's nominal catenary IK puts the true receiver on the target."""
    r = run_day(mosaic, step_s=60.0, start=START, duration_s=300, seed=1, closed_loop=False,
                errors=TwinErrors.none(), wind=WindSpec(mean_m_s=0.0))
    s = r.summary()
    assert "catenary" in r.settings["kinematics"]
    assert s["tracking_steps"] >= 4 and s["fk_failures"] == 0
    # the tension loop's length offsets (load-cell noise, the slew) move the pose only to second order
    # through the catenaries' nonlinear compliance: tens of micrometres, far below the 40 mm tolerance
    assert s["position_error_max_m"] < 1e-4
    assert s["axis_error_p95_rad"] < 2e-4


def test_catenary_default_closed_loop_beats_the_open_loop(mosaic):
    """A few catenary steps with the default errors: the loop removes most of the open loop's error."""
    kw = dict(step_s=30.0, start=START, duration_s=600, seed=4)
    sc, so = (run_day(mosaic, closed_loop=c, **kw).summary() for c in (True, False))
    assert sc["tracking_steps"] >= 10 and sc["fk_failures"] == 0 and so["fk_failures"] == 0
    assert sc["position_error_p50_m"] < 0.5 * so["position_error_p50_m"]
    assert sc["position_error_p95_m"] <= 0.040 and sc["measurement_error_p95_m"] <= 0.010
    assert not sc["left_safe_set"] and not so["left_safe_set"]


def test_a_run_needs_a_time(mosaic):
    with pytest.raises(ValueError, match="date or a start"):
        run_day(mosaic)


def test_a_ctrl_c_inside_a_compiled_call_is_still_a_ctrl_c():
    """numba turns a SIGINT that arrives during a compiled call into a SystemError caused by the
    KeyboardInterrupt; the run must still say it was interrupted (simulate then skips the open loop)."""
    from cabletrack.sim.runner import _interrupted

    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("CPUDispatcher(<function f>) returned a result with an exception set") from ki
    except SystemError as err:
        assert _interrupted(err)
    assert _interrupted(KeyboardInterrupt())
    assert not _interrupted(ValueError("a real failure"))

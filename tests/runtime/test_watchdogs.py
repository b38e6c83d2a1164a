"""The watchdogs on the as-fast-as-sources clock (SourceClock: the real clock of replays, whose time
the test advances as a source would): each flag rises exactly at its limit, names its reason and
action, and falls when the stream recovers; an hour of watching takes no wall time."""

from __future__ import annotations

import datetime as dt
import math
import time

import numpy as np
import pytest

from cabletrack.runtime.backends import DriveFeedback, SourceClock, WindReading
from cabletrack.runtime.states import Action
from cabletrack.runtime.watchdogs import (CameraWatchdog, CycleWatchdog, DriveWatchdog, PoseWatchdog, WatchdogConfig,
                                          Watchdogs, WindWatchdog)

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def at(s: float) -> dt.datetime:
    return T0 + dt.timedelta(seconds=s)


def test_camera_lost_after_n_frame_periods_and_back():
    d = CameraWatchdog("ne-1", T0, frame_period_s=0.1, missing_frames=3)
    assert d.health(at(0.3)).ok and not d.health(at(0.31)).ok  # never started: counted from the start
    assert "no frame yet for 0.31 s (3 frame periods of 0.1 s)" == d.health(at(0.31)).reason
    for k in range(10):
        d.frame(at(0.1 * k))
    h = d.health(at(0.9 + 0.3))
    assert h.ok
    h = d.health(at(0.9 + 0.301))
    assert not h.ok and h.action is Action.HOLD and h.name == "camera ne-1" and "no frame for 0.301 s" in h.reason
    d.frame(at(0.5))  # an old frame arriving late does not refresh the camera
    assert not d.health(at(1.3)).ok
    d.frame(at(1.3))
    assert d.health(at(1.3)).ok
    with pytest.raises(ValueError, match="missing_frames"):
        CameraWatchdog("x", T0, frame_period_s=0.1, missing_frames=0)


def test_pose_invalid_for_longer_than_the_timeout_stows():
    d = PoseWatchdog(T0, timeout_s=30)
    d.pose(at(1), True)
    for k in range(2, 40):
        d.pose(at(k), False, "3 LEDs seen, 6 needed")
    assert d.health(at(31)).ok
    h = d.health(at(31.5))
    assert not h.ok and h.action is Action.STOW and h.reason == \
        "no valid pose for 30.5 s (limit 30 s) (last: 3 LEDs seen, 6 needed)"
    d.pose(at(40), True)
    assert d.health(at(40)).ok


def test_drive_silence_and_fault_give_estop():
    d = DriveWatchdog(T0, timeout_s=1.0)
    fb = lambda s, fault="": DriveFeedback(at(s), np.zeros(8), None, fault)  # noqa: E731
    d.feedback(fb(0.0))
    assert d.health(at(1.0)).ok
    h = d.health(at(1.2))
    assert not h.ok and h.action is Action.ESTOP and h.reason == "no feedback for 1.2 s (limit 1 s)"
    d.feedback(fb(1.2))
    assert d.health(at(1.2)).ok
    d.feedback(fb(1.3, "winch 3: over-current"))
    h = d.health(at(1.3))
    assert not h.ok and h.reason == "drive fault: winch 3: over-current"
    d.feedback(fb(1.25))  # older than the last: ignored, the fault stands
    assert not d.health(at(1.3)).ok


def test_cycle_overrun():
    d = CycleWatchdog(period_s=0.1)
    assert d.health(T0).ok
    d.cycle(at(0), at(0.1))
    assert d.health(at(0.1)).ok
    d.cycle(at(0.1), at(0.25))
    h = d.health(at(0.25))
    assert not h.ok and h.action is Action.HOLD and "took 0.15 s, longer than the control period 0.1 s" in h.reason
    d.cycle(at(0.25), at(0.3))
    assert d.health(at(0.3)).ok


def test_wind_gust_latches_until_calm():
    d = WindWatchdog(T0, design_wind_m_s=15, resume_fraction=0.8, calm_s=60, timeout_s=10)
    speeds = {0: 5, 5: 14.9, 10: 21, 15: 16, 20: 13, 25: 11, 30: 11.5, 35: 12, 40: 12.5, 45: 10, 100: 10, 105: 10}
    ok = {}
    for s, v in speeds.items():
        d.wind(WindReading(at(s), v))
        ok[s] = d.health(at(s)).ok
    # 12 m/s is the resume threshold (0.8 x 15): 12.5 at 40 s restarts the calm, so calm from 45 s to 105 s
    assert ok == {0: True, 5: True, 10: False, 15: False, 20: False, 25: False, 30: False, 35: False, 40: False,
                  45: False, 100: False, 105: True}
    d.wind(WindReading(at(110), 30))
    h = d.health(at(110))
    assert h.action is Action.STOW and h.reason.startswith("wind 30 m/s above the design wind 15 m/s")


def test_wind_reading_missing_and_nan():
    d = WindWatchdog(T0, design_wind_m_s=15, calm_s=0, timeout_s=10)
    assert d.health(at(10)).ok and d.health(at(10.5)).reason == "no wind reading for 10.5 s (limit 10 s)"
    d.wind(WindReading(at(11), math.nan))  # a broken anemometer is a doubt
    assert d.health(at(11)).reason.startswith("a wind reading that is not a number")
    d.wind(WindReading(at(12), 3))
    assert d.health(at(12)).ok  # calm_s = 0: the first calm reading resumes


def test_watchdogs_on_the_source_clock_run_faster_than_real_time():
    """An hour of 10 Hz frames from two cameras, one of which stops for 2 s at 30 min: watched on the
    SourceClock, advanced by the frames' timestamps; takes well under a second of wall time."""
    clock = SourceClock(T0)
    cfg = WatchdogConfig(frame_period_s=0.1, control_period_s=0.1, design_wind_m_s=15, camera_missing_frames=3,
                         weather_timeout_s=120)
    dogs = Watchdogs(cfg, clock, ["a", "b"], drives=False)
    wall = time.monotonic()
    lost = []
    for k in range(36000):
        t = at(0.1 * k)
        clock.advance_to(t)
        dogs.frame("a", t)
        if not 18000 <= k < 18020:
            dogs.frame("b", t)
        dogs.pose(t, True)
        if k % 100 == 0:
            dogs.wind(WindReading(t, 4.0))
        if k % 10 == 0 or 18000 <= k < 18030:
            h = {x.name: x for x in dogs.health()}
            assert set(h) == {"camera a", "camera b", "pose", "cycle", "wind"}  # no drives in this run
            if not h["camera b"].ok:
                lost.append(k)
    assert time.monotonic() - wall < 10  # an hour of source time
    assert lost == list(range(18003, 18020))  # raised after 3 periods without a frame, until b is back
    with pytest.raises(ValueError, match="unknown camera 'c'"):
        dogs.frame("c", T0)


def test_health_at_a_given_time():
    """The cycle reads the flags at its own time, which may be earlier than the clock's."""
    clock = SourceClock(T0)
    cfg = WatchdogConfig(frame_period_s=0.1, control_period_s=5, design_wind_m_s=15, camera_missing_frames=3)
    dogs = Watchdogs(cfg, clock, ["a"], drives=False, weather=False)
    dogs.frame("a", at(1.0))
    clock.advance_to(at(1.5))
    assert not {h.name: h for h in dogs.health()}["camera a"].ok  # 0.5 s > 3 frame periods
    assert {h.name: h for h in dogs.health(at(1.2))}["camera a"].ok

"""The state machine: every transition of the rules (table-driven), the ESTOP latch, the HOLD timeout,
the sun's hysteresis, and the events' reasons."""

from __future__ import annotations

import datetime as dt
import math

import pytest

from cabletrack.runtime.states import (Action, Command, Event, Health, Inputs, State, StateConfig,
                                       StateMachine)

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
CFG = StateConfig(min_elevation_rad=math.radians(15), elevation_hysteresis_rad=math.radians(1), hold_timeout_s=60)
SUN = math.radians(60)

CAMERA_LOST = Health("camera ne-1", False, Action.HOLD, "no frame for 3 frame periods")
OVERRUN = Health("cycle", False, Action.HOLD, "cycle took 0.3 s, period 0.1 s")
GUST = Health("wind", False, Action.STOW, "wind 21 m/s above the design wind 15 m/s")
POSE_LOST = Health("pose", False, Action.STOW, "no valid pose for 30 s")
DRIVE_LOST = Health("drives", False, Action.ESTOP, "no feedback for 1.2 s")
DRIVE_OK = Health("drives", True, Action.ESTOP)


def machine(state: State, *, active=True, operator_stow=False, operator_hold=False) -> StateMachine:
    m = StateMachine(CFG, state=state, entered=T0)
    m._active, m._operator_stow, m._operator_hold = active, operator_stow, operator_hold
    return m


def inputs(t_s=0.0, *, pose=True, sun=SUN, health=(), command=None) -> Inputs:
    return Inputs(T0 + dt.timedelta(seconds=t_s), pose, "" if pose else "3 LEDs seen, 6 needed", sun,
                  tuple(health), command)


# (from state, kwargs of the machine, inputs, expected state, a word the reason must contain)
TRANSITIONS = [
    # IDLE
    (State.IDLE, dict(active=False), inputs(), State.IDLE, None),  # nothing commanded: stays
    (State.IDLE, dict(active=False), inputs(health=[GUST]), State.IDLE, None),
    (State.IDLE, dict(active=False), inputs(command=Command.TRACK), State.TRACKING, "operator track"),
    (State.IDLE, dict(active=False), inputs(command=Command.TRACK, pose=False), State.HOLD, "LEDs"),
    (State.IDLE, dict(active=False), inputs(command=Command.TRACK, sun=math.radians(5)), State.STOW, "sun at 5.00"),
    (State.IDLE, dict(active=False), inputs(command=Command.STOW), State.STOW, "operator"),
    (State.IDLE, dict(active=False), inputs(health=[DRIVE_LOST]), State.ESTOP, "no feedback"),
    (State.IDLE, dict(active=False), inputs(command=Command.ESTOP), State.ESTOP, "emergency"),
    # TRACKING
    (State.TRACKING, {}, inputs(), State.TRACKING, None),
    (State.TRACKING, {}, inputs(pose=False), State.HOLD, "3 LEDs seen"),
    (State.TRACKING, {}, inputs(health=[CAMERA_LOST]), State.HOLD, "camera ne-1"),
    (State.TRACKING, {}, inputs(health=[OVERRUN]), State.HOLD, "cycle took"),
    (State.TRACKING, {}, inputs(health=[GUST]), State.STOW, "design wind"),
    (State.TRACKING, {}, inputs(health=[POSE_LOST]), State.STOW, "no valid pose"),
    (State.TRACKING, {}, inputs(sun=math.radians(14.9)), State.STOW, "below 15.00 deg"),
    (State.TRACKING, {}, inputs(sun=math.nan), State.STOW, "sun elevation unknown"),
    (State.TRACKING, {}, inputs(command=Command.STOW), State.STOW, "operator"),
    (State.TRACKING, {}, inputs(health=[DRIVE_LOST]), State.ESTOP, "drives: no feedback"),
    (State.TRACKING, {}, inputs(health=[DRIVE_OK]), State.TRACKING, None),  # a healthy flag does nothing
    (State.TRACKING, {}, inputs(health=[DRIVE_LOST, GUST], pose=False), State.ESTOP, "drives"),  # ESTOP first
    (State.TRACKING, {}, inputs(health=[GUST], pose=False), State.STOW, "wind"),  # STOW before HOLD
    # HOLD
    (State.HOLD, {}, inputs(30.0, pose=False), State.HOLD, None),  # within the timeout
    (State.HOLD, {}, inputs(61.0, pose=False), State.STOW, "HOLD longer than 60 s"),
    (State.HOLD, {}, inputs(61.0, health=[CAMERA_LOST]), State.STOW, "camera ne-1"),
    (State.HOLD, {}, inputs(10.0), State.TRACKING, "measurement back"),
    (State.HOLD, {}, inputs(health=[GUST]), State.STOW, "wind"),
    (State.HOLD, {}, inputs(health=[DRIVE_LOST]), State.ESTOP, "drives"),
    (State.TRACKING, {}, inputs(command=Command.HOLD), State.HOLD, "operator"),  # the operator holds
    (State.HOLD, dict(operator_hold=True), inputs(600.0), State.HOLD, None),  # ... and it does not time out
    (State.HOLD, dict(operator_hold=True), inputs(command=Command.TRACK), State.TRACKING, "operator track"),
    (State.HOLD, dict(operator_hold=True), inputs(command=Command.STOW), State.STOW, "operator"),
    (State.IDLE, dict(active=False), inputs(command=Command.HOLD), State.IDLE, "nothing is commanded"),
    # STOW
    (State.STOW, {}, inputs(), State.TRACKING, "stow causes cleared"),  # calm and sun back: resume
    (State.STOW, {}, inputs(pose=False), State.HOLD, "LEDs"),  # resume into HOLD when unmeasured
    (State.STOW, {}, inputs(health=[GUST]), State.STOW, None),
    (State.STOW, {}, inputs(sun=math.radians(15.5)), State.STOW, None),  # above the minimum, within the hysteresis
    (State.STOW, {}, inputs(sun=math.radians(16.1)), State.TRACKING, "cleared"),
    (State.STOW, dict(operator_stow=True), inputs(), State.STOW, None),  # an operator stow waits for the operator
    (State.STOW, dict(operator_stow=True), inputs(command=Command.TRACK), State.TRACKING, "cleared"),
    (State.STOW, {}, inputs(command=Command.IDLE), State.IDLE, "operator"),
    (State.STOW, {}, inputs(health=[DRIVE_LOST]), State.ESTOP, "drives"),
    # ESTOP (latched)
    (State.ESTOP, {}, inputs(), State.ESTOP, None),
    (State.ESTOP, {}, inputs(command=Command.TRACK), State.ESTOP, "latched"),
    (State.ESTOP, {}, inputs(command=Command.STOW), State.ESTOP, "latched"),
    (State.ESTOP, {}, inputs(command=Command.RESET, health=[DRIVE_LOST]), State.ESTOP, "reset refused, still: drives"),
    (State.ESTOP, {}, inputs(command=Command.RESET, health=[DRIVE_OK]), State.IDLE, "operator reset"),
]


@pytest.mark.parametrize("start, kwargs, inp, expected, word", TRANSITIONS,
                         ids=[f"{s.value}-{i}" for i, (s, *_) in enumerate(TRANSITIONS)])
def test_transition(start, kwargs, inp, expected, word):
    m = machine(start, **kwargs)
    events = [e for e in m.step(inp) if e.kind != "flag"]  # flags: test_watchdog_flags_*
    assert m.state is expected
    if word is None:
        assert events == []
    else:
        assert len(events) == 1 and word in events[0].reason, events
        ev = events[0]
        assert ev.time == inp.time and ev.from_state == start.value and ev.to_state == expected.value
        assert ev.kind == ("transition" if expected is not start else "refused")
    if expected is not start:
        assert m.entered == inp.time


def test_every_state_pair_that_the_rules_allow_is_exercised():
    """The table covers each reachable (from, to) pair of the rules at least once."""
    pairs = {(s, e) for s, _, _, e, _ in TRANSITIONS if s is not e}
    allowed = {(State.IDLE, State.TRACKING), (State.IDLE, State.HOLD), (State.IDLE, State.STOW),
               (State.IDLE, State.ESTOP), (State.TRACKING, State.HOLD), (State.TRACKING, State.STOW),
               (State.TRACKING, State.ESTOP), (State.HOLD, State.TRACKING), (State.HOLD, State.STOW),
               (State.HOLD, State.ESTOP), (State.STOW, State.TRACKING), (State.STOW, State.HOLD),
               (State.STOW, State.IDLE), (State.STOW, State.ESTOP), (State.ESTOP, State.IDLE)}
    assert pairs == allowed


def test_idle_is_refused_while_the_receiver_is_out():
    for s in (State.TRACKING, State.HOLD):
        m = machine(s)
        (ev,) = m.step(inputs(command=Command.IDLE, pose=s is State.TRACKING))
        assert m.state is s and ev.kind == "refused" and "stow first" in ev.reason


def test_reset_outside_estop_is_refused_and_changes_nothing():
    m = machine(State.TRACKING)
    (ev,) = m.step(inputs(command=Command.RESET))
    assert m.state is State.TRACKING and ev.kind == "refused"


def test_estop_latch_holds_through_recovery_until_reset():
    """The drive comes back, the sun is up, the pose is valid: still ESTOP until an explicit reset,
    and the reset goes to IDLE, not back to tracking."""
    m = machine(State.TRACKING)
    m.step(inputs(0, health=[DRIVE_LOST]))
    (back,) = m.step(inputs(1, health=[DRIVE_OK]))  # the drive back is said, the latch stays
    assert back.kind == "flag" and back.reason == "cleared: drives" and m.state is State.ESTOP
    for k in range(2, 20):
        assert m.step(inputs(k, health=[DRIVE_OK])) == [] and m.state is State.ESTOP
    (ev,) = m.step(inputs(20, health=[DRIVE_OK], command=Command.RESET))
    assert m.state is State.IDLE and ev == Event(T0 + dt.timedelta(seconds=20), "transition", "ESTOP", "IDLE",
                                                "operator reset")
    assert m.step(inputs(21)) == [] and m.state is State.IDLE  # reset does not restart tracking
    m.step(inputs(22, command=Command.TRACK))
    assert m.state is State.TRACKING


def test_measurement_loss_holds_then_stows_then_resumes():
    """A fault sequence in time: invalid poses HOLD at once, STOW after hold_timeout_s, and the
    return of valid poses resumes tracking (the hold-timeout cause clears with its causes)."""
    m = machine(State.TRACKING)
    states = []
    for k in range(0, 100):
        m.step(inputs(float(k), pose=not 10 <= k < 80))
        states.append(m.state)
    assert states[9] is State.TRACKING and states[10] is State.HOLD
    assert states[70] is State.HOLD and states[71] is State.STOW  # 61 s after entering HOLD at t = 10 s
    assert states[79] is State.STOW and states[80] is State.TRACKING


def test_gust_stows_and_calm_resumes():
    m = machine(State.TRACKING)
    seq = [m.step(inputs(float(k), health=[GUST] if 5 <= k < 15 else [])) for k in range(20)]
    reasons = [e.reason for evs in seq for e in evs]
    assert [e.to_state for evs in seq for e in evs] == ["STOW", "TRACKING"]
    assert "design wind" in reasons[0]
    assert seq[5] and seq[15]


def test_sunset_then_sunrise_with_hysteresis():
    m = machine(State.TRACKING)
    elev_deg = [20, 16, 15.2, 14.9, 14.0, 15.3, 15.9, 16.05, 20]
    states = []
    for k, e in enumerate(elev_deg):
        m.step(inputs(float(k), sun=math.radians(e)))
        states.append(m.state.value)
    assert states == ["TRACKING"] * 3 + ["STOW"] * 4 + ["TRACKING"] * 2


def test_config_is_checked():
    with pytest.raises(ValueError, match="hold_timeout_s"):
        StateConfig(min_elevation_rad=0.2, hold_timeout_s=-1)
    with pytest.raises(ValueError, match="min_elevation_rad"):
        StateConfig(min_elevation_rad=math.nan)


def test_watchdog_flags_raised_and_cleared_while_held_are_events():
    """A camera lost while the receiver is already held for its pose, and back while still held: each
    is an event of its own (no transition would say it); the flag a transition names is not repeated."""
    m = machine(State.TRACKING)
    (hold,) = m.step(inputs(0, pose=False))
    assert hold.kind == "transition" and hold.to_state == "HOLD"
    (lost,) = m.step(inputs(1, pose=False, health=[CAMERA_LOST]))
    assert (lost.kind, lost.from_state, lost.to_state) == ("flag", "HOLD", "HOLD")
    assert lost.reason == "raised: camera ne-1: no frame for 3 frame periods"
    assert m.step(inputs(2, pose=False, health=[CAMERA_LOST])) == []  # still raised: said once
    (back,) = m.step(inputs(3, pose=False))
    assert back.kind == "flag" and back.reason == "cleared: camera ne-1" and m.state is State.HOLD
    m = machine(State.TRACKING)
    (ev,) = m.step(inputs(0, health=[CAMERA_LOST]))  # the transition names the camera: no flag beside it
    assert ev.kind == "transition" and "camera ne-1" in ev.reason
    (ev,) = m.step(inputs(1))  # back: the resume is the transition, no "cleared" beside it
    assert ev.kind == "transition" and ev.to_state == "TRACKING"


def test_watchdog_flags_while_stowed_and_idle():
    m = machine(State.STOW, operator_stow=True)
    (ev,) = m.step(inputs(0, health=[GUST]))
    assert ev.kind == "flag" and ev.reason.startswith("raised: wind: ") and m.state is State.STOW
    m = machine(State.IDLE, active=False)
    (ev,) = m.step(inputs(0, health=[CAMERA_LOST, DRIVE_OK]))  # a healthy flag is not raised
    assert ev.kind == "flag" and ev.reason.startswith("raised: camera ne-1") and m.state is State.IDLE

"""The runtime's state machine: IDLE, TRACKING, HOLD, STOW, ESTOP; every transition an event with its reason.

Pure logic: no I/O and no clock of its own; :meth:`StateMachine.step` takes the inputs of one cycle
(:class:`Inputs`: the cycle's time, whether its pose is valid, the sun's elevation, the watchdogs'
health flags and an operator command) and returns the events it caused.

The rules, in priority order (the safe action on any doubt is HOLD, then STOW; a lost drive is ESTOP):

1. ESTOP is latched: only an operator ``reset`` leaves it, to IDLE, and only when no ESTOP-flag is
   still raised (a refused reset is an event too). Any other command in ESTOP is refused.
2. An operator ``estop``, or any health flag whose action is ESTOP (a drive lost or faulted), gives ESTOP.
3. IDLE (the service is up, nothing commanded) is left only by an operator ``track`` or ``stow``;
   ``idle`` is accepted from STOW (and IDLE) only: the receiver is parked before it is left alone.
4. STOW when any of: the operator stowed (until the operator's ``track``); the sun below
   ``min_elevation_rad`` (sunset; in STOW it must be ``elevation_hysteresis_rad`` higher to resume, so
   that dawn does not chatter); a health flag whose action is STOW (wind above the design wind, no
   weather data, no valid pose for the pose watchdog's time); HOLD for longer than ``hold_timeout_s``
   (this cause clears once the HOLD causes are gone, or on the operator's ``track``).
5. HOLD when the cycle's pose is invalid or untrusted, or a health flag whose action is HOLD is
   raised (a camera lost, a cycle overrun), or the operator held (until the operator's ``track``; an
   operator's ``hold`` does not time out into STOW: the operator is watching). HOLD keeps the last
   correction (the controller's job). A ``hold`` from IDLE is refused: there is nothing to hold.
6. Otherwise TRACKING: leaving STOW or HOLD when their causes are gone is the resume.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from enum import Enum

__all__ = ["State", "Action", "Command", "Health", "Inputs", "Event", "StateConfig", "StateMachine"]


class State(str, Enum):
    IDLE = "IDLE"
    TRACKING = "TRACKING"
    HOLD = "HOLD"
    STOW = "STOW"
    ESTOP = "ESTOP"


class Action(str, Enum):
    """What the state machine does while a health flag is raised."""

    HOLD = "HOLD"
    STOW = "STOW"
    ESTOP = "ESTOP"


class Command(str, Enum):
    """Operator commands."""

    TRACK = "track"
    HOLD = "hold"
    STOW = "stow"
    IDLE = "idle"
    ESTOP = "estop"
    RESET = "reset"


@dataclass(frozen=True)
class Health:
    """One watchdog's verdict. name: what is watched (``camera ne-1``, ``pose``, ``drives``, ``cycle``,
    ``wind``); ok: healthy; action: what to do while not ok; reason: why not ok ('' when ok)."""

    name: str
    ok: bool
    action: Action
    reason: str = ""


@dataclass(frozen=True)
class Inputs:
    """The inputs of one step. time: timezone-aware (the source's time, not the wall's);
    pose_valid/pose_reason: this cycle's measurement; sun_elevation_rad [rad] (NaN: unknown, which
    counts as below the horizon); health: the watchdogs' flags; command: an operator command or None."""

    time: _dt.datetime
    pose_valid: bool
    pose_reason: str = ""
    sun_elevation_rad: float = math.nan
    health: tuple[Health, ...] = ()
    command: Command | None = None


@dataclass(frozen=True)
class Event:
    """An event of the run. kind: ``transition`` (a state change), ``refused`` (a command that
    was not obeyed) or ``flag`` (a watchdog's flag raised or cleared that no transition names);
    from_state/to_state: state names (equal for a refused command or a flag); reason: why."""

    time: _dt.datetime
    kind: str
    from_state: str
    to_state: str
    reason: str


@dataclass(frozen=True)
class StateConfig:
    """min_elevation_rad: sun elevation below which the receiver stows [rad];
    elevation_hysteresis_rad: how much higher the sun must be to resume from STOW [rad];
    hold_timeout_s: HOLD longer than this stows [s]."""

    min_elevation_rad: float
    elevation_hysteresis_rad: float = math.radians(1.0)
    hold_timeout_s: float = 60.0

    def __post_init__(self):
        for name in ("min_elevation_rad", "elevation_hysteresis_rad", "hold_timeout_s"):
            v = getattr(self, name)
            if not math.isfinite(v) or (name != "min_elevation_rad" and v < 0):
                raise ValueError(f"StateConfig.{name} must be a finite number >= 0, got {v!r}")


def _flags(health, action: Action) -> list[str]:
    return [f"{h.name}: {h.reason}" if h.reason else h.name for h in health if not h.ok and h.action is action]


@dataclass
class StateMachine:
    """The state machine (rules in the module docstring). ``state`` and ``entered`` (the time the
    state was entered, None before the first step) are read by the caller; :meth:`step` changes them."""

    config: StateConfig
    state: State = State.IDLE
    entered: _dt.datetime | None = None
    _active: bool = field(default=False, repr=False)  # tracking or stowing was commanded (left IDLE)
    _operator_stow: bool = field(default=False, repr=False)
    _operator_hold: bool = field(default=False, repr=False)
    _hold_timed_out: bool = field(default=False, repr=False)
    _raised: dict = field(default_factory=dict, repr=False)  # the watchdogs' flags up: {name: reason}

    def resume(self, state: "State | str", time: _dt.datetime) -> None:
        """Continue from the state a previous run of the service recorded last (a restart): ESTOP
        stays latched until a reset; IDLE stays IDLE; TRACKING, HOLD and STOW are a commanded
        receiver (the operator's stow or hold is not kept: the restart's own command decides)."""
        st = State(state)
        self.state, self.entered = st, time
        self._active = st is not State.IDLE
        self._operator_stow = self._operator_hold = self._hold_timed_out = False

    def _go(self, t, to: State, reason: str, events: list) -> None:
        if to is not self.state:
            events.append(Event(t, "transition", self.state.value, to.value, reason))
            self.state, self.entered = to, t

    def _refuse(self, t, reason: str, events: list) -> None:
        events.append(Event(t, "refused", self.state.value, self.state.value, reason))

    def step(self, inputs: Inputs) -> list[Event]:
        """Apply one cycle's inputs; returns the events (transitions, refused commands and watchdog
        flags), in order."""
        events = self._rules(inputs)
        return events + self._flag_events(inputs, events)

    def _flag_events(self, inputs: Inputs, events: list[Event]) -> list[Event]:
        """A ``flag`` event for each watchdog flag raised or cleared that no transition of this step
        names: a camera lost while already in HOLD for another cause, or back while still held."""
        now = {h.name: h.reason for h in inputs.health if not h.ok}
        moved = any(e.kind == "transition" for e in events)
        parts = [p for e in events if e.kind == "transition" for p in e.reason.split("; ")]
        st, out = self.state.value, []
        for name, reason in now.items():
            if name not in self._raised and not any(p == name or f"{name}: " in p for p in parts):
                out.append(Event(inputs.time, "flag", st, st, f"raised: {name}: {reason}" if reason else f"raised: {name}"))
        if not moved:
            out += [Event(inputs.time, "flag", st, st, f"cleared: {name}") for name in self._raised if name not in now]
        self._raised = now
        return out

    def _rules(self, inputs: Inputs) -> list[Event]:
        t, cmd, events = inputs.time, inputs.command, []
        if self.entered is None:
            self.entered = t
        estop = _flags(inputs.health, Action.ESTOP)
        # 1. the latch
        if self.state is State.ESTOP:
            if cmd is Command.RESET:
                if estop:
                    self._refuse(t, "reset refused, still: " + "; ".join(estop), events)
                else:
                    self._active = self._operator_stow = self._operator_hold = self._hold_timed_out = False
                    self._go(t, State.IDLE, "operator reset", events)
            elif cmd is not None:
                self._refuse(t, f"{cmd.value} refused: ESTOP is latched, only a reset leaves it", events)
            return events
        # 2. emergency stop
        if cmd is Command.ESTOP or estop:
            self._go(t, State.ESTOP, "operator emergency stop" if cmd is Command.ESTOP else "; ".join(estop), events)
            return events
        # 3. operator commands
        if cmd is Command.RESET:
            self._refuse(t, "reset refused: not in ESTOP", events)
        elif cmd is Command.IDLE:
            if self.state in (State.STOW, State.IDLE):
                self._active = self._operator_stow = self._operator_hold = self._hold_timed_out = False
                self._go(t, State.IDLE, "operator", events)
            else:
                self._refuse(t, f"idle refused in {self.state.value}: stow first", events)
        elif cmd is Command.STOW:
            self._active = self._operator_stow = True
            self._operator_hold = False
        elif cmd is Command.HOLD:
            if self.state is State.IDLE:
                self._refuse(t, "hold refused in IDLE: nothing is commanded (track or stow first)", events)
            else:
                self._operator_hold, self._operator_stow = True, False
        elif cmd is Command.TRACK:
            self._active, self._operator_stow, self._operator_hold, self._hold_timed_out = True, False, False, False
        if self.state is State.IDLE and not self._active:
            return events
        # 4-6. the receiver is commanded: STOW, HOLD or TRACKING
        hold = ([f"pose: {inputs.pose_reason}" if inputs.pose_reason else "pose invalid"]
                if not inputs.pose_valid else []) + _flags(inputs.health, Action.HOLD)
        if not hold:
            self._hold_timed_out = False
        elif self.state is State.HOLD and (t - self.entered).total_seconds() > self.config.hold_timeout_s:
            self._hold_timed_out = True
        if self._operator_hold:
            hold.append("operator")
        stow = ["operator"] if self._operator_stow else []
        e, cfg = inputs.sun_elevation_rad, self.config
        need = cfg.min_elevation_rad + (cfg.elevation_hysteresis_rad if self.state is State.STOW else 0.0)
        if not e >= need:  # NaN (unknown) counts as below
            stow.append("sun elevation unknown" if math.isnan(e) else
                        f"sun at {math.degrees(e):.2f} deg, below {math.degrees(need):.2f} deg")
        stow += _flags(inputs.health, Action.STOW)
        if self._hold_timed_out:
            stow.append(f"HOLD longer than {cfg.hold_timeout_s:g} s: " + "; ".join(hold))
        if stow:
            self._go(t, State.STOW, "; ".join(stow), events)
        elif hold:
            self._go(t, State.HOLD, "; ".join(hold), events)
        else:
            why = {State.HOLD: "operator track" if cmd is Command.TRACK else "measurement back",
                   State.STOW: "stow causes cleared",
                   State.IDLE: "operator track"}.get(self.state, "")
            self._go(t, State.TRACKING, why, events)
        return events

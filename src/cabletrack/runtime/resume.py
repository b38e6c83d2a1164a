"""Restart: a service started on the telemetry database of an earlier run resumes it.

What a restart knows is what the plant knows: the last committed cycle of the telemetry (its time,
its state, its command) and the drives' feedback (where the drums are now). :func:`resume_cycle`
puts a :class:`~cabletrack.runtime.cycle.Cycle` where the earlier run left off, before its first
cycle:

- time: the first control period after the last recorded cycle, on the run's grid
  (``start + k * period``); with a real clock the cycle's own lateness rule takes it to the wall's time;
- state: the last cycle's (:meth:`StateMachine.resume`): an ESTOP stays latched until a reset, and
  no ``track`` is given at the start then; otherwise the start's ``track`` as for any start;
- the controller: no commissioning (the drums are tensioned already); its last command is where the
  drives are: the pose the nominal model puts at the drums' lengths (forward kinematics), the
  tension offset that makes the model's lengths of that pose the drums' own, no speed; the loop's
  correction is recovered as that pose's offset from the target (position and axis) when the
  receiver was tracking or holding and the offset is within the controller's limits, so the first
  command continues the last one instead of re-learning the offset (zero otherwise: a slew or a
  stow, after which the loop learns it), and so is the spin about the axis the model sees there;
- the pose: tracked from the prediction when the last cycle's measurement was valid.
- the model (:func:`restore_model`, before :func:`resume_cycle`): with online identification, the
  controller continues with the last model the earlier run identified and took (the telemetry's
  ``models``), and later fits are judged against it; the samples start anew. Without online
  identification, or with other cable or tower models, the run is the nominal model's and an event
  says why the identified one is not used.

The first command after a restart is therefore the controller's usual rate-limited step from the
drums' position: no jump larger than one control step's rate limit (``max_speed * period``).
"""

from __future__ import annotations

import datetime as _dt
import math

import numpy as np

from .states import Command, Event, State

__all__ = ["resume_time", "resume_cycle", "restore_model"]


def resume_time(start: _dt.datetime, period_s: float, last: _dt.datetime) -> tuple[int, _dt.datetime]:
    """The first period after ``last`` on the grid ``start + k * period_s`` (k >= 0): (k, its time)."""
    k = max(math.floor((last - start).total_seconds() / period_s + 1e-9) + 1, 0)  # a later start: from it
    return k, start + _dt.timedelta(seconds=k * period_s)


def resume_cycle(cycle, last: dict, *, run: int | None = None) -> Event:
    """Put ``cycle`` (not yet run) where the run whose last committed cycle is ``last`` (a
    ``TelemetryWriter.last_cycle()`` dict) left off (module docstring); returns the ``restart``
    event (written by the caller)."""
    from cabletrack.control.controller import axis_error_vector
    from cabletrack.geometry import R_from_rvec, rvec_from_R

    k, t = resume_time(cycle.start, cycle.period, last["time_utc"])
    cycle.k, cycle.last_time, cycle.resumed = k, t, True
    state = State(last["state"])
    cycle.machine.resume(state, t)
    cycle.start_command = None if state is State.ESTOP else Command.TRACK
    how = "no drives"
    ctrl = cycle.ctrl
    if ctrl is not None:
        fb = cycle.b.drives.feedback()
        if fb is not None:
            L, how = ctrl.drum.length_from_angle(np.asarray(fb.drum_angles_rad, float)), "the drives' feedback"
        elif last.get("commands_m") is not None:
            L, how = np.asarray(last["commands_m"], float), "the last recorded command (no drive feedback)"
        else:
            L = None
        if L is not None:
            target, _, _ = cycle.target(t)
            prior = _pose(last, "measured") if last.get("measured_valid") else None
            prior = _pose(last, "target") if prior is None else prior
            res, info = ctrl.model.fk(L, np.zeros(3), target if prior is None else prior)
            T = np.asarray(res.T_W_R, float)
            ik = ctrl.model.ik(T, ctrl.force_W)
            ctrl.T_cmd = ctrl.T_safe = T
            ctrl.lengths = np.asarray(ik.unstretched_lengths, float)
            ctrl.delta = L - ctrl.lengths  # the command at T is the drums' lengths
            ctrl.velocity = np.zeros_like(L)
            ctrl.t_last = None
            if state in (State.TRACKING, State.HOLD):
                cfg = ctrl.cfg
                c_p = T[:3, 3] - target[:3, 3]
                a_t = target[:3, 2]
                c_a = axis_error_vector(a_t, T[:3, 2])
                c_a = c_a - np.dot(c_a, a_t) * a_t
                # within the controller's limits it is the correction in force; beyond them the
                # receiver was still slewing to the target (the loop then learns the offset anew)
                if np.linalg.norm(c_p) <= cfg.max_correction_m and np.linalg.norm(c_a) <= cfg.max_correction_rad:
                    ctrl.I_p, ctrl.I_a, ctrl.c = c_p, c_a, np.concatenate([c_p, c_a])
                    # and the spin about the axis where the model sees the drums (free for the optics; a
                    # spin of 0 would turn the drums by centimetres when the model is an identified one)
                    rest = R_from_rvec(c_a).T @ T[:3, :3] @ target[:3, :3].T
                    ctrl.spin_rad = float(np.dot(rvec_from_R(rest), a_t))
            how += "" if info.converged else " (the nominal model's pose did not converge)"
    cycle._last_valid = t if last.get("measured_valid") else None
    ev_state = state.value
    what = f"run {run}: " if run is not None else ""
    return Event(t, "restart", ev_state, ev_state,
                 f"{what}resumed after cycle {last['cycle']} ({ev_state} at {_iso(last['time_utc'])}); the last "
                 f"command from {how}" + ("; ESTOP stays latched until a reset" if state is State.ESTOP else ""))


def restore_model(cycle, record: dict | None, time: _dt.datetime) -> Event | None:
    """Continue with the model the earlier run identified (module docstring): ``record`` is the
    telemetry's last model (``TelemetryWriter.last_model()``, None: none was identified), ``time``
    the restart's. Returns the event that says which model the run continues with (None when no model
    was recorded)."""
    from cabletrack.cdpr.identify import Identification, identified_model

    if record is None:
        return None
    state = cycle.machine.state.value
    when = f"the model identified at {_iso(record['time_utc'])} (cycle {record['cycle']})"
    online = cycle.online
    if online is None or cycle.ctrl is None:
        return Event(time, "model-not-restored", state, state,
                     f"{when} is not used: this run does not identify online ([identification] every_s); the "
                     "nominal model")
    o = online.identifier
    if (record["kinematics"], record["towers"]) != (o.kinematics, o.towers):
        return Event(time, "model-not-restored", state, state,
                     f"{when} is of {record['kinematics']} cables and {record['towers']} towers, this run's "
                     f"identification of {o.kinematics} and {o.towers}: the nominal model")
    try:
        ident = Identification.from_record(record["identification"])
        o.adopt(ident)
    except ValueError as err:
        return Event(time, "model-not-restored", state, state, f"{when} cannot be used ({err}): the nominal model")
    # before resume_cycle: the drums' lengths are read through it
    cycle.ctrl.model = identified_model(cycle.plant, ident, kinematics=o.kinematics, towers=o.towers,
                                        home_lengths_m=o.home_lengths_m)
    info = record["identification"].get("info") or {}
    rms = info.get("rms_mm")
    return Event(time, "model-restored", state, state,
                 f"controller model: {when}" + (f", {rms:.2f} mm rms on its samples" if rms is not None else ""))


def _iso(t) -> str:
    return t.isoformat() if hasattr(t, "isoformat") else str(t)


def _pose(row: dict, prefix: str) -> np.ndarray | None:
    from cabletrack.geometry.transforms import R_from_quat_xyzw

    p = [row.get(f"{prefix}_{c}_m") for c in "xyz"]
    q = [row.get(f"{prefix}_q{c}") for c in "xyzw"]
    if any(v is None or not np.isfinite(v) for v in p + q):
        return None
    T = np.eye(4)
    T[:3, :3] = R_from_quat_xyzw(np.array(q, float))
    T[:3, 3] = p
    return T

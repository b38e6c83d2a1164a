"""The cycle: frames -> frame sets -> pose -> state and watchdogs -> controller -> drives -> telemetry,
once per control period, on the run's clock.

The loop (:meth:`Cycle.run`) is one function call per stage; each stage's wall time goes into the
cycle's telemetry row (``latency_s``: frames, grouping, pose, state, control, drives, cycle, and the
previous row's telemetry write):

1. **frames** (:meth:`Cycle.frames_stage`): the frames the sources give up to the cycle's time
   feed their cameras' watchdogs and the :class:`~cabletrack.runtime.grouping.FrameGrouper`; the
   newest released frame set is this cycle's measurement (older ones are superseded: the pose rate
   is one per control period, the frame rate the cameras');
2. **pose** (:meth:`Cycle.pose_stage`): ``pose.estimate_pose`` on the set's blobs, tracking from
   the controller's prediction (the last command minus its estimate of the plant's offset, as
   ``sim.runner`` does) while the last valid pose is at most ``track_window_s`` old (the parked,
   commissioned receiver counts as one at the start), a cold start otherwise (lost); the pose
   watchdog is fed;
3. **state** (:meth:`Cycle.state_stage`): the wind reading and the drives' feedback feed their
   watchdogs; the flags, the pose's verdict, the sun's elevation and an operator command go into the
   :class:`~cabletrack.runtime.states.StateMachine`;
4. **control** (:meth:`Cycle.control_stage`): ``TrackingController.step`` with the target pose
   (sun + aim) at the cycle's time: TRACKING with the measurement, HOLD without it (the correction is
   held), STOW toward the stow pose; IDLE and ESTOP send nothing (the drives hold);
5. **drives** (:meth:`Cycle.drives_stage`): the set-points out; then the winches' inner tension loop
   (``controller.retension`` from the load cells, ``tension_iterations`` passes, up to 10 while a
   tension is outside its bounds: the runner's rule);
6. **telemetry** (:meth:`Cycle.telemetry_stage`): one row, the events (state transitions, the
   controller's events, the start and end of each rate-limited slew as ``slew`` / ``on-target``),
   and for a twin the true pose (``truth``).

With online identification (``[identification] every_s``; ``runtime.online``), each TRACKING cycle
with a valid pose and the load cells read is offered as a sample (the pose of this cycle's frames
with the lengths the drums held since the last cycle and the tensions read before this command);
the fits run in a child process, and a finished one is judged and, when better, swapped in after
the cycle's drives stage (events ``model-identified`` / ``model-kept``), so the next period is the
new model's.

Time is the sources' (the frames' timestamps): cycle k runs at ``start + k * period`` (or at the
clock's time when it is late: it then reads the frames, the wind and the watchdogs as they are
now, and the cycle watchdog reports the overrun) and the clock is asked to wait for it (``SourceClock``: at once; ``ScaledClock``: ``speed`` times the wall, read
from the start again once the start-up is over: a clock with a ``restart`` method). Before
the first cycle the drives are commissioned at the stow pose (30 periods of the tension loop at the
parked receiver, before the start time, as the runner does), and the operator command ``track`` is
given. A stop request (:meth:`Cycle.request_stop`: the CLI's SIGTERM/SIGINT) brings the receiver to
the safe state (STOW: the cycle goes on with an operator ``stow`` until the controller's stow
command is no longer rate-limited; HOLD: the drives keep their last set-points) and ends with a
``shutdown`` event whose ``to_state`` is that state.

The runtime knows no backend: the frames, drives, weather and clock come in :class:`Backends`, and
a twin adds a ``truth`` callable (its true pose), which only the telemetry reads.

Front ends (OPC UA, the web page) meet the loop in two places: an
:class:`~cabletrack.runtime.operator.OperatorChannel` whose oldest request the loop takes once a
cycle (written as a ``command`` event naming who gave it, before the state machine's verdict), and
a :class:`~cabletrack.runtime.status.StatusBoard` on which each cycle publishes its
:class:`~cabletrack.runtime.status.Snapshot` and events once its telemetry row is written.
"""

from __future__ import annotations

import datetime as _dt
import math
import threading
import time as _time
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from cabletrack.control.controller import Measurement, TrackingController
from cabletrack.control.nominal import nominal_model
from cabletrack.control.safety import stow_pose

from .config import measuring_cameras
from .backends import Clock, Drives, Frame, FrameSource, Weather
from .grouping import FrameGrouper, FrameSet
from .operator import OperatorChannel, OperatorRequest
from .states import Command, Event, State, StateConfig, StateMachine, Inputs
from .status import CameraStatus, Snapshot, StatusBoard
from .telemetry import CycleRecord, TelemetryWriter
from .watchdogs import WatchdogConfig, Watchdogs

__all__ = ["Backends", "Cycle", "RunOutcome", "ASSUMED_SIGMA_PX"]

ASSUMED_SIGMA_PX = 0.5  # the centroid sigma for blobs that carry none (sim.sensor's) [px]
COMMISSION_STEPS = 30  # tension-loop periods at the stow pose before the start (sim.runner's)
MAX_STOW_CYCLES = 720  # a stop waits at most this many control periods for the stow


@dataclass
class Backends:
    """What the cycle talks to. frames: one FrameSource (all cameras); drives: or None (measuring
    only); weather: or None; clock; truth: a callable giving the true pose (4, 4) (twin only)."""

    frames: FrameSource
    drives: Drives | None
    weather: Weather | None
    clock: Clock
    truth: Callable[[], np.ndarray] | None = None


@dataclass
class RunOutcome:
    """cycles: written; state: the last one; stopped: a stop was requested (else the run's end or the
    sources' end); run_s: the run's time covered [s]; wall_s: [s]; speed: run_s / wall_s [1]."""

    cycles: int
    state: str
    stopped: bool
    run_s: float
    wall_s: float

    @property
    def speed(self) -> float:
        return self.run_s / self.wall_s if self.wall_s > 0 else math.inf


@dataclass
class _Pose:
    """The pose stage's output: measurement (or None: no frame set), n_cameras, cold (a cold start)."""

    measurement: Measurement | None
    n_cameras: int = 0
    cold: bool = False


class Cycle:
    """The runtime's cycle for a resolved RunConfig ``cfg`` and its Plant (see the module docstring).

    writer: the TelemetryWriter; kinematics: the controller's nominal model ('catenary' | 'straight');
    tension_iterations: passes of the inner tension loop per period; track_window_s: how old the last
    valid pose may be to track from the prediction [s] (default two control periods); operator: the
    channel front ends submit commands to (None: only the start's ``track`` and a stop request);
    status: the board each cycle is published on (None: not published)."""

    def __init__(self, cfg, plant, backends: Backends, writer: TelemetryWriter, *, kinematics: str = "catenary",
                 tension_iterations: int = 1, track_window_s: float | None = None,
                 operator: OperatorChannel | None = None, status: StatusBoard | None = None):
        from cabletrack import pose

        if cfg.start_utc is None:
            raise ValueError("the cycle needs the run's start time (cfg.start_utc)")
        self.cfg, self.plant, self.b, self.writer = cfg, plant, backends, writer
        self.period = float(cfg.rates.control_period_s)
        self.start = cfg.start_utc
        self.cameras = tuple(cfg.cameras)
        self._pose = pose
        self.calibrated = measuring_cameras(cfg, plant)  # the calibrated network, or the plant's design
        self.layout = pose.LedLayout.from_plant(plant)
        self.grouper = FrameGrouper(self.cameras, by=cfg.grouping.by, tolerance_s=cfg.tolerance_s,
                                    deadline_s=cfg.deadline_s)
        t = cfg.timeouts
        self._dog_config = WatchdogConfig(
            frame_period_s=cfg.frame_period_s, control_period_s=self.period,
            design_wind_m_s=plant.site.design_wind_m_s, camera_missing_frames=t.camera_missing_frames,
            pose_timeout_s=t.pose_s, drive_timeout_s=max(t.drive_s, self.period),
            weather_timeout_s=t.weather_s, wind_resume_fraction=t.wind_resume_fraction, calm_s=t.calm_s)
        self.dogs = self._watchdogs()
        self.machine = StateMachine(StateConfig(math.radians(plant.aim.min_elevation_deg),
                                                math.radians(cfg.states.elevation_hysteresis_deg), t.hold_s))
        model, model_file = nominal_model(plant, kinematics), None
        if cfg.identification.model is not None and backends.drives is not None:  # an identified robot
            from cabletrack.control.nominal import home_lengths, identified_model_from_file

            model, model_file = identified_model_from_file(plant, cfg.identification.model,
                                                           home_lengths_m=home_lengths(plant, kinematics))
            if model_file.kinematics != kinematics:
                raise ValueError(f"identification.model = {cfg.identification.model!r} is a model of "
                                 f"{model_file.kinematics} cables, this run's controller {kinematics}: identify "
                                 f"with --kinematics {kinematics}, or run with --kinematics {model_file.kinematics}")
        self.ctrl = (TrackingController(plant, check_lengths=False, model=model, wind_resume_s=t.calm_s)
                     if backends.drives is not None else None)
        self.online = None  # runtime.online.BackgroundIdentification, when configured
        self._identified = None  # a model taken this cycle, for the telemetry's models table
        online_cfg = cfg.identification.online_config()
        if online_cfg is not None and self.ctrl is not None:
            from cabletrack.control.nominal import home_lengths
            from cabletrack.control.online_identification import OnlineIdentifier

            from .online import BackgroundIdentification

            # the fit models the towers wherever the plant file has their structure (as sim.runner)
            fit_towers = "compliant" if any(t.structure is not None for t in plant.towers) else "rigid"
            self.online = BackgroundIdentification(OnlineIdentifier(
                plant, kinematics, fit_towers, online_cfg, home_lengths_m=home_lengths(plant, kinematics),
                cameras=list(self.calibrated)))
            if model_file is not None:  # the fits are judged against the model in use
                self.online.identifier.adopt(model_file.identification)
        self._held_lengths: np.ndarray | None = None  # what the drums hold since the last cycle [m]
        self._cells_at_pose: np.ndarray | None = None  # the load cells before this cycle's command [N]
        self.tension_iterations = int(tension_iterations)
        self.track_window_s = 2 * self.period if track_window_s is None else float(track_window_s)
        self._frames: Iterator[Frame] = iter(backends.frames.frames())
        self._pending: Frame | None = None
        self._sources_done = False
        self._last_valid: _dt.datetime | None = None
        self._last_T: np.ndarray | None = None  # the last valid pose (the prior when measuring only)
        self._slewing = False
        self._stop = threading.Event()
        self._stop_reason = ""
        self._telemetry_s = 0.0
        self.operator, self.status = operator, status
        self._cam_frames = {c: 0 for c in self.cameras}  # frames received, per camera
        self._cam_period = {c: 0 for c in self.cameras}  # ... in the current control period
        self._cam_last: dict[str, _dt.datetime] = {}
        self._cam_blobs = {c: -1 for c in self.cameras}
        self._wind = None  # the last wind reading
        self._state_reason = ""
        self.cycles = 0
        self.last_time = self.start  # the time of the last cycle
        self.k = 0  # the next cycle's period: it runs at start + k * period (or later)
        self.resumed = False  # set by runtime.resume: no commissioning, the earlier run's state
        self.start_command: Command | None = Command.TRACK  # the service's own command at the start

    def _watchdogs(self) -> Watchdogs:
        b = self.b
        return Watchdogs(self._dog_config, b.clock, self.cameras, drives=b.drives is not None,
                         weather=b.weather is not None)

    # --- control of the run ----------------------------------------------------------------
    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the loop to bring the receiver to the safe state and end (safe from a signal handler)."""
        self._stop_reason = self._stop_reason or reason
        self._stop.set()

    def time_of(self, k: int) -> _dt.datetime:
        return self.start + _dt.timedelta(seconds=k * self.period)

    def t_s(self, t: _dt.datetime) -> float:
        """Seconds from the run's start (the controller's time) [s]."""
        return (t - self.start).total_seconds()

    # --- the stages ---------------------------------------------------------------------------
    def frames_stage(self, t: _dt.datetime, lat: dict) -> FrameSet | None:
        """Pull the frames up to t, feed the camera watchdogs and the grouper; the newest set released."""
        sets: list[FrameSet] = []
        grouping = 0.0
        while not self._sources_done:
            f = self._pending
            if f is None:
                f = next(self._frames, None)
                if f is None:
                    self._sources_done = True
                    break
            if f.timestamp > t:
                self._pending = f
                break
            self._pending = None
            if f.camera in self.dogs.cameras:
                self.dogs.frame(f.camera, f.timestamp)
                self._cam_frames[f.camera] += 1
                self._cam_period[f.camera] += 1
                self._cam_last[f.camera] = f.timestamp
                if f.blobs is not None:
                    self._cam_blobs[f.camera] = len(np.asarray(f.blobs.uv).reshape(-1, 2))
            g0 = _time.perf_counter()
            sets += self.grouper.add(f, now=f.timestamp)
            grouping += _time.perf_counter() - g0
        g0 = _time.perf_counter()
        sets += self.grouper.flush() if self._sources_done else self.grouper.release_due(t)
        lat["grouping"] = grouping + _time.perf_counter() - g0
        if hasattr(self.b.frames, "take_latency"):  # a source with LED detection (runtime.detection)
            lat.update(self.b.frames.take_latency())
        return sets[-1] if sets else None

    def pose_stage(self, t: _dt.datetime, fs: FrameSet | None) -> _Pose:
        """The pose of the frame set (tracking or a cold start); feeds the pose watchdog."""
        if fs is None:
            self.dogs.pose(t, False, "no frame set")
            return _Pose(None)
        uv, sig = {}, {}
        for name, f in fs.frames.items():
            if f.blobs is None:
                continue  # an image without detected blobs (detection is not in this cycle yet)
            uv[name] = np.asarray(f.blobs.uv, float).reshape(-1, 2)
            s = np.asarray(f.blobs.sigma_px, float)
            sig[name] = np.where(np.isfinite(s), s, ASSUMED_SIGMA_PX)
        cold = self._last_valid is None or (t - self._last_valid).total_seconds() > self.track_window_s
        # measuring only (no controller): track from the last valid pose
        prior = None if cold else (self._predicted() if self.ctrl is not None else self._last_T)
        if prior is None:
            cold = True
        res, _ = self._pose.estimate_pose(self.calibrated, self.plant.led_positions_m,
                                          self._pose.Observations(uv=uv, sigma_px=sig), prior=prior, layout=self.layout)
        cov = None if getattr(res, "covariance", None) is None else np.asarray(res.covariance, float)
        m = Measurement(bool(res.valid), np.asarray(res.T_W_R, float), cov,
                        "" if res.valid else str(getattr(res, "reason", "")))
        if m.valid:
            self._last_valid, self._last_T = fs.time, m.T_W_R
        self.dogs.pose(fs.time, m.valid, m.reason)
        return _Pose(m, len(uv), cold)

    def _predicted(self) -> np.ndarray:
        T = self.ctrl.T_cmd.copy()
        T[:3, 3] = self.ctrl.predicted_center()
        return T

    def target(self, t: _dt.datetime):
        """The aim at t: (T_W_R (4, 4), trackable, sun elevation [rad])."""
        from cabletrack.optics import trajectory

        _, a = trajectory(self.plant, [t], trackable_only=False)
        return a.T_W_R[0], bool(a.trackable[0]), float(a.elevation_rad[0])

    def state_stage(self, t: _dt.datetime, p: _Pose, elevation: float, command: Command | None):
        """Feed the wind and drive watchdogs, step the state machine; returns (events, wind (3,) or None)."""
        wind_W = None
        if self.b.weather is not None:
            r = self.b.weather.wind(t)
            if r is not None:
                self.dogs.wind(r)
                self._wind = r
                d = r.direction_rad if math.isfinite(r.direction_rad) else 0.0
                wind_W = -r.speed_m_s * np.array([math.sin(d), math.cos(d), 0.0])  # it blows away from d
        if self.b.drives is not None:
            fb = self.b.drives.feedback()
            if fb is not None:
                self.dogs.drive_feedback(fb)
        m = p.measurement
        valid = m is not None and m.valid
        reason = "" if valid else ("no frame set" if m is None else (m.reason or "invalid pose"))
        self._health = self.dogs.health(t)
        events = self.machine.step(Inputs(t, valid, reason, elevation, self._health, command))
        return events, wind_W

    def control_stage(self, t: _dt.datetime, target, trackable: bool, p: _Pose, wind_W):
        """The controller's command for the state (None: nothing sent)."""
        if self.ctrl is None:
            return None
        s, t_s = self.machine.state, self.t_s(t)
        if s in (State.IDLE, State.ESTOP):
            self.ctrl.t_last = t_s  # the drives hold: the next step's rate limit counts from now
            return None
        fb = self.b.drives.feedback()
        tensions = None if fb is None else fb.tensions_n
        self._cells_at_pose = None if tensions is None else np.array(tensions, float)
        meas = p.measurement if s is State.TRACKING else None
        return self.ctrl.step(t_s, target, trackable and s is not State.STOW, meas, wind_W, tensions)

    def drives_stage(self, t: _dt.datetime, cmd) -> None:
        """Send the set-points, then the winches' inner tension loop (the runner's rule)."""
        if cmd is None:
            return
        drives = self.b.drives
        drives.command(t, cmd.lengths_m)
        self._held_lengths = np.array(cmd.lengths_m, float)
        lo, hi = self.plant.cable.tension_min_n, self.plant.cable.tension_max_n
        last = None
        for it in range(10):
            fb = drives.feedback()
            tens = None if fb is None else fb.tensions_n
            if tens is None or (it >= self.tension_iterations and lo <= tens.min() and tens.max() <= hi):
                break
            if last is not None and np.array_equal(tens, last):
                break  # the load cells have not answered the last pass yet (servo drives): not repeated
            last = tens
            self._held_lengths = np.array(self.ctrl.retension(tens), float)
            drives.command(t, self._held_lengths)

    def telemetry_stage(self, t, target, p: _Pose, cmd, events: list[Event], lat: dict) -> int:
        """One row, its events and the truth (twin); returns the cycle number."""
        w0 = _time.perf_counter()
        fb = self.b.drives.feedback() if self.b.drives is not None else None
        m = p.measurement
        lat["telemetry"] = self._telemetry_s  # the previous row's write: this one's is not over yet
        rec = CycleRecord(
            time=t, state=self.machine.state.value, target_T_W_R=target,
            # a failed solve may leave NaN in its pose: recorded as none (the row would not write)
            measured_T_W_R=None if m is None or not np.isfinite(m.T_W_R).all() else m.T_W_R,
            measured_valid=None if m is None else m.valid,
            measured_covariance=None if m is None else m.covariance,
            commands_m=None if cmd is None else cmd.lengths_m,
            drum_angles_rad=None if fb is None else fb.drum_angles_rad,
            tensions_n=None if fb is None else fb.tensions_n, latency_s=lat)
        k = self.writer.write_cycle(rec)
        state = self.machine.state.value
        for ev in events:
            self.writer.write_event(ev, cycle=k)
        if cmd is not None:
            for e in cmd.events:  # the controller's (measurement missing, clamped, wind ...)
                self.writer.write_event(Event(t, e.kind, state, state, e.message), cycle=k)
            if cmd.rate_limited != self._slewing:
                self._slewing = cmd.rate_limited
                self.writer.write_event(Event(t, "slew" if cmd.rate_limited else "on-target", state, state,
                                              "the winches' rate limits cut the step: slewing" if cmd.rate_limited
                                              else "the command reaches its target within the rate limits"), cycle=k)
        if self._identified is not None:
            o = self.online.identifier
            self.writer.write_model(t, k, o.kinematics, o.towers, self._identified)
            self._identified = None
        truth = None
        if self.b.truth is not None:
            truth = self.b.truth()
            self.writer.write_truth(k, truth)
        self._telemetry_s = _time.perf_counter() - w0
        self.cycles += 1
        if self.status is not None:
            self._publish(k, t, target, m, truth, cmd, fb, events, lat)
        return k

    def _publish(self, k, t, target, m, truth, cmd, fb, events, lat) -> None:
        """The cycle's Snapshot and events on the status board (the front ends' view)."""
        from cabletrack.pose.solve import pose_error

        def errors(T):
            if T is None:
                return None, None
            e = pose_error(np.asarray(T, float), target)
            return float(e["position_m"]), float(e["axis_rad"])

        valid = m is not None and bool(m.valid)
        pos_err, axis_err = errors(m.T_W_R if valid else None)
        true_pos, true_axis = errors(truth)
        reason = next((ev.reason for ev in reversed(events) if ev.kind == "transition"), None)
        self._state_reason = self._state_reason if reason is None else reason
        health = getattr(self, "_health", ())
        cam_ok = {h.name[len("camera "):]: h for h in health if h.name.startswith("camera ")}
        rate = 1.0 / self.period
        cams = tuple(CameraStatus(c, self._cam_frames[c], self._cam_last.get(c), self._cam_period[c] * rate,
                                  self._cam_blobs[c], cam_ok[c].ok if c in cam_ok else True,
                                  cam_ok[c].reason if c in cam_ok else "") for c in self.cameras)
        self._cam_period = {c: 0 for c in self.cameras}
        w = self._wind
        cab = self.plant.cable
        snap = Snapshot(
            cycle=k, time=t, state=self.machine.state.value, state_reason=self._state_reason,
            state_since=self.machine.entered, target_T_W_R=target,
            measured_T_W_R=None if m is None else m.T_W_R, measured_valid=valid,
            covariance=None if m is None else m.covariance, position_error_m=pos_err, axis_error_rad=axis_err,
            true_T_W_R=truth, true_position_error_m=true_pos, true_axis_error_rad=true_axis,
            commands_m=None if cmd is None else cmd.lengths_m,
            drum_angles_rad=None if fb is None else fb.drum_angles_rad,
            tensions_n=None if fb is None else fb.tensions_n,
            tension_bounds_n=(float(cab.tension_min_n), float(cab.tension_max_n)),
            wind_m_s=None if w is None else float(w.speed_m_s),
            wind_direction_deg=None if w is None or not math.isfinite(w.direction_rad) else math.degrees(w.direction_rad),
            latency_s=dict(lat), health=tuple(health), cameras=cams)
        self.status.publish(snap, events)

    # --- the loop -----------------------------------------------------------------------------
    def commission(self) -> None:
        """The drives' tension loop at the parked receiver before the start (the runner's 30 periods)."""
        self.target(self.start)  # the first call imports and caches: not in the first cycle's time
        if self.ctrl is None:
            return
        T0 = stow_pose(self.plant)
        cells = None
        for j in range(COMMISSION_STEPS):
            t = self.time_of(-(COMMISSION_STEPS - j))
            cmd = self.ctrl.step(self.t_s(t), T0, False, None, np.zeros(3), cells)
            self.b.drives.command(t, cmd.lengths_m)
            fb = self.b.drives.feedback()
            cells = None if fb is None else fb.tensions_n
            self._held_lengths = np.array(cmd.lengths_m, float)
        self.ctrl.t_last = None
        if self.online is not None:  # the identified model's compiled code, loaded now rather than at its swap
            o = self.online.identifier
            nominal_model(self.plant, o.kinematics, towers=o.towers).fk(self._held_lengths, np.zeros(3), T0)
        # the parked receiver is where the commissioning put it: the first pose tracks from there
        # (a cold start, about 1 s, would be a minute of run time at --speed 60)
        self._last_valid = self.start

    def step(self, command: Command | None = None, request: OperatorRequest | None = None) -> tuple[int, object]:
        """One cycle at the next period's time; returns (its telemetry cycle number, the command sent).
        command: given by the service itself; request: an operator's (its command is used, and a
        ``command`` event names who gave it)."""
        self.b.clock.sleep_until(self.time_of(self.k))
        # a late cycle (a scaled or real clock that ran ahead) runs at the clock's time: the frames,
        # the wind and the watchdogs are read as they are now; the periods it missed are skipped
        c0, lat = self.b.clock.now(), {}
        t = self.last_time = max(self.time_of(self.k), c0)
        self.k = max(self.k + 1, math.floor(self.t_s(t) / self.period + 1e-9) + 1)
        w0 = _time.perf_counter()
        fs = self.frames_stage(t, lat)
        lat["frames"] = _time.perf_counter() - w0 - lat["grouping"]
        s0 = _time.perf_counter()
        p = self.pose_stage(t, fs)
        lat["pose"] = _time.perf_counter() - s0
        s0 = _time.perf_counter()
        target, trackable, elevation = self.target(t)
        if request is not None:
            command = request.command
        events, wind_W = self.state_stage(t, p, elevation, command)
        if request is not None:
            s = self.machine.state.value if not events else events[0].from_state
            events.insert(0, Event(t, "command", s, s, request.describe()))
        lat["state"] = _time.perf_counter() - s0
        s0 = _time.perf_counter()
        cmd = self.control_stage(t, target, trackable, p, wind_W)
        lat["control"] = _time.perf_counter() - s0
        s0 = _time.perf_counter()
        held, cells = self._held_lengths, self._cells_at_pose  # what this cycle's frames saw
        self.drives_stage(t, cmd)
        lat["drives"] = _time.perf_counter() - s0
        if self.online is not None:
            self._identify_online(t, p, held, cells, events)
        lat["cycle"] = _time.perf_counter() - w0
        self.dogs.cycle(c0, self.b.clock.now())
        return self.telemetry_stage(t, target, p, cmd, events, lat), cmd

    def _identify_online(self, t, p: _Pose, held, cells, events: list) -> None:
        """Swap in a finished fit's model when it is better; offer this cycle as a sample (module
        docstring). Between two periods: the drives got this cycle's command from the model in use."""
        upd = self.online.poll()
        s = self.machine.state.value
        if upd is not None:
            if upd.accepted and self.ctrl.replace_model(upd.model):
                events.append(Event(t, "model-identified", s, s, f"controller model replaced: {upd.reason}"))
                self._identified = upd.identification  # recorded with this cycle: a restart resumes with it
            else:
                events.append(Event(t, "model-kept", s, s, upd.reason if not upd.accepted else
                                    "the identified model finds no equilibrium at the commanded lengths"))
        m = p.measurement
        if (self.machine.state is State.TRACKING and m is not None and m.valid and m.covariance is not None
                and held is not None and cells is not None):
            temperature = float("nan")  # the cables' temperature is not measured here
            self.online.offer(self.t_s(t), self.period, m.T_W_R, m.covariance, held, cells, temperature)

    def run(self) -> RunOutcome:
        """Commission, track until the run's end (cfg.end_utc; None: until stopped) or a stop request,
        then the safe state on a stop (module docstring)."""
        w0 = _time.perf_counter()
        if not self.resumed:
            self.commission()
        restart = getattr(self.b.clock, "restart", None)
        if restart is not None:  # a scaled clock: the start-up was not run time
            restart()
            self.dogs = self._watchdogs()
        end, command = self.cfg.end_utc, self.start_command
        try:
            while not self._stop.is_set() and (end is None or self.time_of(self.k) <= end):
                request = self.operator.take() if self.operator is not None and command is None else None
                if request is None:
                    self.step(command)
                else:
                    self.step(request=request)
                command = None
                if self._sources_done:  # a recording that ended (a twin's sources end with the run)
                    break
            stopped = self._stop.is_set()
            if stopped:
                self._safe_state()
        finally:
            if self.online is not None:  # a fit still running is of no use to a stopped service
                self.online.close()
        self.writer.flush()
        run_s = self.t_s(self.last_time) if self.cycles else 0.0
        return RunOutcome(self.cycles, self.machine.state.value, stopped, run_s, _time.perf_counter() - w0)

    def _safe_state(self) -> None:
        safe, t = self.cfg.states.safe_state, self.last_time
        if safe == "STOW" and self.ctrl is not None and self.machine.state is not State.ESTOP:
            command = Command.STOW
            for _ in range(MAX_STOW_CYCLES):
                _, cmd = self.step(command)
                command = None
                if cmd is not None and cmd.mode == "stow" and not cmd.rate_limited:
                    break
            t = self.last_time
            reached = self.machine.state.value
        else:
            reached = self.machine.state.value if self.machine.state is State.ESTOP else safe
        self.writer.write_event(Event(t, "shutdown", self.machine.state.value, reached,
                                      f"{self._stop_reason}: receiver in {reached}, service stopped"),
                                cycle=self.writer.next_cycle - 1 if self.cycles else None)

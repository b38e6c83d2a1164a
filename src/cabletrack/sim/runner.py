"""A day of the digital twin: the sun, the aim, the controller, the true plant, the cameras, in a loop.

One step (period ``step_s``) at time t_k:

1. the controller gets the target pose (sun + aim), whether it is trackable, the pose measured after
   the previous step and the anemometer's reading, and commands cable lengths (drum angles);
2. the true plant settles: forward kinematics of the TRUE plant for those drum angles, at the cables'
   temperature, under the true loads and the wind's drag (quasi-static: the loop is much slower than
   the cables' dynamics);
3. the sensor measures the true pose (fast mode: projected LEDs through the true cameras, estimated with
   the calibrated ones).

Errors are counted while the receiver tracks (mode 'track', not slewing under the winches' rate limit):
position error = |true centre - target centre|, axis error = angle between the true and target axes
(spin is free), measurement error = |measured centre - true centre| over the valid measurements that
were not injected as bad. The safe set is checked on the TRUE receiver every step (centre in the
workspace, true tensions within their bounds).

The same seed gives the same true plant, wind, faults and noise for a closed and an open loop run.
"""

from __future__ import annotations

import logging
import time as _time
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from cabletrack.control.controller import Event, TensionExcitation, TrackingController
from cabletrack.control.nominal import home_lengths, nominal_model
from cabletrack.control.online_identification import OnlineIdentifier
from cabletrack.control.safety import stow_pose
from cabletrack.exchange.provenance import versions as _versions
from cabletrack.geometry import rvec_from_R

from .faults import Fault, default_faults, state_at
from .sensor import PoseSensor
from .twin import TwinErrors, WindSpec, twin_world

log = logging.getLogger(__name__)


@dataclass
class DayResult:
    """The record of one simulated day.

    times: DatetimeIndex (n,) UTC; arrays: name -> (n, ...) array (see ``runner.ARRAYS``); events: list
    of Event; settings: what made the run (inputs, versions); twin: the true plant's drawn errors;
    wall_time_s: [s].
    """

    times: pd.DatetimeIndex
    arrays: dict
    events: list
    settings: dict
    twin: dict
    wall_time_s: float
    closed_loop: bool
    finished: bool = True

    def calibration_mask(self) -> np.ndarray:
        """The steps of the calibration sweep before the day (mode 'calib')."""
        return self.arrays["mode"] == "calib"

    def tracking_mask(self) -> np.ndarray:
        a = self.arrays
        return (a["mode"] == "track") & ~a["rate_limited"]

    def summary(self) -> dict:
        """The figures of summary.json (see the module docstring for their definitions)."""
        return summarize(self)


ARRAYS = {
    "t_s": "seconds from the first step [s]",
    "mode": "'track', 'stow' or 'calib' (the calibration sweep before the day: the target is a sweep pose)",
    "tension_change_n": "(n, c) the excitation's planned tension change (null space of the wrench matrix) [N]",
    "trackable": "the sun may be tracked (optics.aim)",
    "target_center_m": "(n, 3) target centre [m]", "target_axis": "(n, 3) target axis",
    "true_center_m": "(n, 3) true centre [m]", "true_axis": "(n, 3) true axis",
    "cmd_center_m": "(n, 3) commanded centre (nominal model) [m]",
    "meas_center_m": "(n, 3) measured centre [m] (NaN where invalid)",
    "meas_rotvec_rad": "(n, 3) measured orientation, rotation vector of R_W_R [rad] (NaN where invalid)",
    "meas_covariance": "(n, 6, 6) the measurement's covariance over (rotation vector [rad], translation [m])",
    "tensions_measured_n": "(n, c) the load cells' tensions after the step [N] (NaN where none)",
    "lengths_settled_m": "(n, c) the commanded lengths the true plant settled on, after the winches' tension loop [m]",
    "meas_valid": "measurement valid", "meas_bad": "measurement injected bad (fault)",
    "meas_sigma_m": "largest position sigma of the measurement [m]",
    "meas_used": "a measurement closed the loop at this step",
    "lengths_m": "(n, c) commanded unstretched lengths [m]", "tensions_n": "(n, c) true tensions [N]",
    "correction": "(n, 6) the loop's correction (position [m], axis [rad])",
    "wind_m_s": "(n, 3) wind velocity [m/s]", "wind_force_n": "(n, 3) drag on the receiver [N]",
    "cable_temperature_c": "cable temperature [degC]", "rate_limited": "the winches' limits cut the step",
    "fk_converged": "the true plant's equilibrium was found (FKInfo.balanced: slack cables included)", "safe": "true receiver in the safe set",
    "position_error_m": "|true - target centre| [m]", "axis_error_rad": "true vs target axis [rad]",
    "measurement_error_m": "|measured - true centre| [m]",
}


def day_window(plant, date, step_s: float, margin_s: float = 900.0):
    """Times (UTC DatetimeIndex) of the day's run: from ``margin_s`` before the first trackable instant
    to ``margin_s`` after the last one, at ``step_s`` [s]; plus the AimResult at those times."""
    from cabletrack.optics import trajectory
    from cabletrack.sun import day_times

    coarse = day_times(date, plant.site.timezone, "60s")
    _, a = trajectory(plant, coarse, trackable_only=False)
    if not a.trackable.any():
        raise ValueError(f"the sun is never trackable at {plant.name!r} on {date}")
    first = coarse[np.argmax(a.trackable)] - pd.Timedelta(seconds=margin_s + 60)
    last = coarse[len(a.trackable) - 1 - np.argmax(a.trackable[::-1])] + pd.Timedelta(seconds=margin_s + 60)
    times = pd.date_range(first, last, freq=pd.Timedelta(seconds=step_s))
    return times


def run_day(plant, date=None, *, step_s: float | None = None, mode: str = "fast", seed: int = 0,
            closed_loop: bool = True, errors: TwinErrors = TwinErrors(), wind: WindSpec = WindSpec(),
            faults: list[Fault] | str | None = None, start=None, duration_s: float | None = None,
            noise_px: float = 0.2, spurious: float = 0.5, tension_iterations: int = 1, kinematics: str = "catenary",
            progress=None, towers: str = "rigid", nominal_towers: str | None = None,
            controller_model=None, online_identification=None, excitation: TensionExcitation | None = None,
            calibration: "CalibrationSweep | None" = None, controller_identification=None) -> DayResult:
    """Simulate a day (or a window of it) of the tracker on the twin.

    plant: nominal Plant with cables and cameras; date: 'YYYY-MM-DD' (local calendar day at the site);
    step_s: control period [s] (default plant.controller.step_s); mode: 'fast' | 'images'; seed: one
    seed for the true plant, wind, noise and faults; closed_loop: False for the open loop; errors, wind:
    the twin's error sizes and wind; faults: a list of Fault, 'default' (one of each kind, see
    faults.default_faults) or None; start: a timezone-aware time to start at instead of the day's window
    (with duration_s [s]) for short runs; tension_iterations: passes of the winches' inner tension loop
    per control period (it runs much faster than the pose loop); progress: callable(done, total)
    called every step; kinematics: 'catenary' (default: cabletrack.cdpr's elastic catenary with
    pulleys for both the controller's nominal model and the true plant, whose cables keep their own EA
    and linear mass) or 'straight' (cdpr's straight elastic cables with the same pulleys for both:
    ignores sag, which at mosaic-30m changes the unstretched lengths by up to 0.43 m; several times
    faster). Both models come from ``cabletrack.cdpr.CableRobotModel``, the nominal one through
    ``cabletrack.control.nominal_model``. towers: the true plant's towers, 'rigid' (default) or
    'compliant' (deflecting, their stiffness off by up to 20 %: sim.twin.TruePlant); nominal_towers:
    the controller's model of them (default the same as towers, with the plant file's stiffness);
    controller_model: a cdpr.RobotModel for the controller instead of the nominal one (an identified
    model, ``cdpr.identify.identified_model``; its name goes into the settings as ``controller_model``);
    controller_identification: the Identification that controller_model is of (with
    online_identification: the fits are judged against it, not against the nominal model);
    online_identification: a control.OnlineIdentificationConfig to identify the robot from the run's
    own tracking and swap the identified model into the controller as it goes (each fit an event,
    ``model-identified`` or ``model-kept``), or None;
    excitation: a control.TensionExcitation, the tensions turned in the null space while tracking (for
    the self-calibration); calibration: a :class:`CalibrationSweep` run just before the day's window
    (the receiver visits its poses, e.g. at night: the cameras see the LEDs), its steps with mode
    'calib' (not in the tracking figures). The sweep's steps lengthen the time grid, so the wind and the
    noise of a seed are not those of the same day without it.

    Returns a DayResult; a KeyboardInterrupt or an error mid-way returns what was simulated so far with
    ``finished=False`` and the reason in the events.
    """
    if not plant.has_cable_robot:
        raise ValueError(f"plant {plant.name!r} has no cable robot to simulate")
    step_s = float(plant.controller.step_s if step_s is None else step_s)
    if not step_s > 0:
        raise ValueError(f"step_s must be > 0, got {step_s}")
    from cabletrack.optics import trajectory

    if start is not None:
        if duration_s is None or duration_s <= 0:
            raise ValueError("a run with start needs duration_s > 0")
        t0 = pd.Timestamp(start)
        if t0.tzinfo is None:
            raise ValueError(f"start must be timezone-aware, got {start!r}")
        times = pd.date_range(t0.tz_convert("UTC"), periods=int(duration_s // step_s) + 1,
                              freq=pd.Timedelta(seconds=step_s))
    elif date is not None:
        times = day_window(plant, date, step_s)
    else:
        raise ValueError("give a date or a start time with duration_s")
    n_cal = 0
    if calibration is not None:
        n_cal, cal_targets = calibration.schedule(step_s)
        times = pd.DatetimeIndex(times[0] - pd.Timedelta(seconds=step_s) * np.arange(n_cal, 0, -1)).append(times)
    times, aimres = trajectory(plant, times, trackable_only=False)
    n = len(times)
    t_s = (times - times[0]).total_seconds().to_numpy()
    target_T = np.array(aimres.T_W_R, dtype=float)
    trackable = aimres.trackable.copy()
    if n_cal:
        target_T[:n_cal] = cal_targets
        trackable[:n_cal] = True

    world = twin_world(plant, times, seed, errors=errors, wind=wind, kinematics=kinematics, towers=towers)
    true, wind_W, temp, rng_sensor, rng_misc = (world.true, world.wind_W, world.temperature_c, world.rng_sensor,
                                                world.rng_misc)
    if isinstance(faults, str):
        if faults != "default":
            raise ValueError(f"faults must be a list, 'default' or None, got {faults!r}")
        tr = np.flatnonzero(aimres.trackable)
        faults = default_faults(plant, t_s[tr[0]], t_s[tr[-1]]) if len(tr) else []
    faults = list(faults or [])
    sensor = PoseSensor(plant, true.camera_T_C_W, rng_sensor, mode=mode, noise_px=noise_px, spurious=spurious)
    ctrl = TrackingController(plant, closed_loop=closed_loop, check_lengths=False, model=controller_model if controller_model is not None
                              else nominal_model(plant, kinematics, towers=nominal_towers or towers),
                              excitation=excitation)

    online = None
    if online_identification is not None:
        # the fit models the towers wherever the plant file has their structure; the winches were
        # homed at the stow pose with the true towers' kind (twin.TruePlant)
        fit_towers = "compliant" if any(t.structure is not None for t in plant.towers) else "rigid"
        home = home_lengths(plant, kinematics, towers=towers)
        online = OnlineIdentifier(plant, kinematics, fit_towers, online_identification, home_lengths_m=home)
        if controller_identification is not None:
            online.adopt(controller_identification)
    nc = len(plant.cables)
    A = {
        "t_s": t_s, "mode": np.full(n, "", dtype="<U5"), "trackable": trackable.copy(),
        "tension_change_n": np.zeros((n, nc)),
        "target_center_m": aimres.center_m.copy(), "target_axis": aimres.axis.copy(),
        "true_center_m": np.full((n, 3), np.nan), "true_axis": np.full((n, 3), np.nan),
        "cmd_center_m": np.full((n, 3), np.nan), "meas_center_m": np.full((n, 3), np.nan),
        "meas_rotvec_rad": np.full((n, 3), np.nan), "meas_covariance": np.full((n, 6, 6), np.nan),
        "tensions_measured_n": np.full((n, nc), np.nan), "lengths_settled_m": np.full((n, nc), np.nan),
        "meas_valid": np.zeros(n, bool), "meas_bad": np.zeros(n, bool), "meas_sigma_m": np.full(n, np.nan),
        "meas_used": np.zeros(n, bool), "lengths_m": np.full((n, nc), np.nan), "tensions_n": np.full((n, nc), np.nan),
        "correction": np.full((n, 6), np.nan), "wind_m_s": wind_W, "wind_force_n": np.full((n, 3), np.nan),
        "cable_temperature_c": temp, "rate_limited": np.zeros(n, bool), "fk_converged": np.zeros(n, bool),
        "safe": np.zeros(n, bool), "position_error_m": np.full(n, np.nan), "axis_error_rad": np.full(n, np.nan),
        "measurement_error_m": np.full(n, np.nan),
    }
    if n_cal:
        A["target_center_m"][:n_cal] = target_T[:n_cal, :3, 3]
        A["target_axis"][:n_cal] = target_T[:n_cal, :3, 2]
    events: list[Event] = []
    if n_cal:
        events.append(Event(0.0, "calibration", f"calibration sweep: {len(calibration.T_W_R)} poses, "
                                                f"{calibration.hold_s:.0f} s each, before the day"))
    for f in faults:
        events.append(Event(f.start_s, f"fault-{f.kind}", f.describe()))
    T_true = stow_pose(plant)
    rng_cells = rng_misc
    load_cells = lambda t: t * (1 + 0.01 * rng_cells.standard_normal(len(t))) + 20 * rng_cells.standard_normal(len(t))  # noqa: E731
    meas = None
    meas_R = []  # (step, measured R_W_R) of the valid measurements
    wall0 = _time.perf_counter()
    finished, k = True, -1
    lengths_warned = False
    ws, tmin, tmax = plant.workspace, plant.cable.tension_min_n, plant.cable.tension_max_n
    try:
        # Commissioning: the day starts stowed with the tensions regulated (the winches' own loop).
        cells = None
        for j in range(30):
            cmd = ctrl.step(-(30 - j) * step_s, stow_pose(plant), False, None, np.zeros(3), cells)
            res, _, _ = true.settle(cmd.lengths_m, temp[0], np.zeros(3), T_true)
            T_true, cells = res.T_W_R, load_cells(res.tensions)
        ctrl.t_last = None
        T_cmd_prev = ctrl.T_cmd
        for k in range(n):
            fs = state_at(faults, t_s[k])
            w = wind_W[k]
            if fs.gust_m_s is not None:
                speed = np.linalg.norm(w)
                w = w * (fs.gust_m_s / speed) if speed > 0 else np.array([fs.gust_m_s, 0.0, 0.0])
                A["wind_m_s"][k] = w
            cmd = ctrl.step(t_s[k], target_T[k], bool(trackable[k]), meas, w, cells)
            events.extend(cmd.events)
            lo, hi = plant.cable.length_min_m, plant.cable.length_max_m
            if not lengths_warned and (cmd.lengths_m.min() < lo or cmd.lengths_m.max() > hi):
                lengths_warned = True
                events.append(Event(t_s[k], "drum-range", f"commanded lengths {cmd.lengths_m.min():.2f}.."
                                    f"{cmd.lengths_m.max():.2f} m outside the drums' [{lo}, {hi}] m "
                                    "(a plant geometry problem; first occurrence)"))
            # prior of the true equilibrium: the last true pose moved as the command moved
            prior = cmd.T_cmd.copy()
            prior[:3, :3] = cmd.T_cmd[:3, :3] @ T_cmd_prev[:3, :3].T @ T_true[:3, :3]
            prior[:3, 3] = cmd.T_cmd[:3, 3] + (T_true[:3, 3] - T_cmd_prev[:3, 3])
            T_cmd_prev = cmd.T_cmd
            res, fki, f_wind = true.settle(cmd.lengths_m, temp[k], w, prior, T_fallback=cmd.T_cmd)
            # the winches' inner tension loop runs much faster than the pose loop: a pass per
            # ``tension_iterations``, more (up to 10) while a tension is out of its bounds, as after a
            # long slew step
            settled = cmd.lengths_m
            for it in range(10):
                if not fki.balanced or (it >= tension_iterations and tmin <= res.tensions.min()
                                          and res.tensions.max() <= tmax):
                    break
                lengths = ctrl.retension(load_cells(res.tensions))
                if not np.array_equal(lengths, settled):  # a winch moved: the receiver settles again
                    res, fki, f_wind = true.settle(lengths, temp[k], w, res.T_W_R)
                settled = lengths
            if not fki.balanced:
                events.append(Event(t_s[k], "fk-failed", f"true plant equilibrium: {fki.reason}"))
            T_true = res.T_W_R
            cells = load_cells(res.tensions) if fki.balanced else None
            m, info = sensor.measure(T_true, _predicted(ctrl),
                                     dead_leds=fs.dead_leds, lost_cameras=fs.lost_cameras, bad_offset_m=fs.bad_offset_m,
                                     sun_vector=aimres.sun_vector[k])
            used = cmd.measurement_used
            meas = m
            if online is not None and cmd.mode == "track" and m.valid and cells is not None:
                _identify_online(online, ctrl, t_s[k], step_s, m, settled, cells, temp[k], events)
            A["mode"][k] = "calib" if k < n_cal else cmd.mode
            if cmd.tension_change_n is not None:
                A["tension_change_n"][k] = cmd.tension_change_n
            A["true_center_m"][k] = T_true[:3, 3]
            A["true_axis"][k] = T_true[:3, 2]
            A["cmd_center_m"][k] = cmd.T_cmd[:3, 3]
            A["meas_valid"][k] = m.valid
            A["meas_bad"][k] = info["bad"]
            A["meas_sigma_m"][k] = m.sigma_position_m if m.valid else np.nan
            A["meas_used"][k] = used
            if m.valid:
                A["meas_center_m"][k] = m.T_W_R[:3, 3]
                meas_R.append((k, m.T_W_R[:3, :3].copy()))  # to rotation vectors after the loop, at once
                if m.covariance is not None:
                    A["meas_covariance"][k] = m.covariance
                A["measurement_error_m"][k] = np.linalg.norm(m.T_W_R[:3, 3] - T_true[:3, 3])
            A["lengths_m"][k] = cmd.lengths_m
            A["lengths_settled_m"][k] = settled
            A["tensions_n"][k] = res.tensions
            if cells is not None:
                A["tensions_measured_n"][k] = cells
            A["correction"][k] = cmd.correction
            A["wind_force_n"][k] = f_wind
            A["rate_limited"][k] = cmd.rate_limited
            A["fk_converged"][k] = fki.balanced
            A["safe"][k] = bool(ws.contains(T_true[:3, 3]) and res.tensions.min() >= tmin
                                and res.tensions.max() <= tmax)
            if not A["safe"][k] and (k == 0 or A["safe"][k - 1]):
                events.append(Event(t_s[k], "unsafe", "the true receiver left the safe set (tensions "
                                    f"{res.tensions.min():.0f}..{res.tensions.max():.0f} N)"))
            if cmd.mode == "track" and k >= n_cal:
                A["position_error_m"][k] = np.linalg.norm(T_true[:3, 3] - aimres.center_m[k])
                # the angle between the axes (np.cross's products, written out: it costs 15 us)
                (u0, u1, u2), (v0, v1, v2) = T_true[:3, 2].tolist(), aimres.axis[k].tolist()
                c = np.clip(np.dot(T_true[:3, 2], aimres.axis[k]), -1, 1)
                A["axis_error_rad"][k] = np.arctan2(np.linalg.norm(np.array((u1 * v2 - u2 * v1, u2 * v0 - u0 * v2,
                                                                             u0 * v1 - u1 * v0))), c)
            if progress is not None:
                progress(k + 1, n)
    except (KeyboardInterrupt, Exception) as err:  # keep what was simulated
        finished = False
        log.debug("run stopped at step %d", k, exc_info=True)
        why = "KeyboardInterrupt (Ctrl-C)" if _interrupted(err) else f"{type(err).__name__}: {err}"
        events.append(Event(t_s[max(k, 0)], "run-stopped", f"stopped at step {k} of {n}: {why}"))
        cut = max(k, 0)
        times = times[:cut]
        A = {key: v[:cut] for key, v in A.items()}
    rows = [i for i, _ in meas_R if i < len(A["meas_rotvec_rad"])]
    if rows:
        A["meas_rotvec_rad"][rows] = rvec_from_R(np.stack([R for i, R in meas_R if i < len(A["meas_rotvec_rad"])]))
    wall = _time.perf_counter() - wall0
    settings = {
        "plant": plant.name, "date": None if date is None else str(date), "step_s": step_s, "mode": mode,
        "seed": seed, "closed_loop": closed_loop, "errors": asdict(errors), "wind": asdict(wind),
        "faults": [asdict(f) for f in faults], "noise_px": noise_px, "spurious_per_camera": spurious,
        "controller": plant.controller.model_dump(), "sensor_backend": sensor.backend,
        "kinematics": {"straight": "straight elastic cables with pulleys, no sag (cabletrack.cdpr)",
                       "catenary": "elastic catenary with pulleys (cabletrack.cdpr), per-cable EA and linear "
                                   "mass in the true plant"}[kinematics],
        "start": times[0].isoformat() if len(times) else None, "versions": _versions(),
    }
    if controller_model is not None:
        settings["controller_model"] = str(controller_model.plant.name)
    if online is not None:
        settings["online_identification"] = {**asdict(online.config), "fits": len(online.updates),
                                              "accepted": sum(u.accepted for u in online.updates),
                                              "samples": online.n_samples}
    if excitation is not None:
        settings["excitation"] = asdict(excitation)
    if calibration is not None:
        settings["calibration"] = {"poses": len(calibration.T_W_R), "hold_s": calibration.hold_s, "steps": n_cal}
    if towers != "rigid" or (nominal_towers or towers) != "rigid":
        settings["towers"] = {"true": towers, "nominal": nominal_towers or towers}
    events.sort(key=lambda e: e.t_s)
    return DayResult(times, A, events, settings, true.summary(), wall, closed_loop, finished)


def _identify_online(online, ctrl, t_s, dt_s, m, lengths, cells, temperature_c, events) -> None:
    """Offer this tracking step to the online identifier; when a fit is due, make it and, if it is
    better, hand the identified model to the controller (control.online_identification)."""
    online.offer(t_s, dt_s, m.T_W_R, m.covariance, lengths, cells, temperature_c)
    if not online.due():
        return
    upd = online.fit()
    if upd.accepted and ctrl.replace_model(upd.model):
        events.append(Event(t_s, "model-identified", f"controller model replaced: {upd.reason}"))
    else:
        events.append(Event(t_s, "model-kept", upd.reason if not upd.accepted else
                            "the identified model finds no equilibrium at the commanded lengths"))


@dataclass
class CalibrationSweep:
    """A calibration sweep before the day: the receiver is commanded to each pose of T_W_R (k, 4, 4) in
    turn and held there for hold_s [s] (the slew from the last pose included)."""

    T_W_R: np.ndarray
    hold_s: float = 300.0

    def __post_init__(self):
        self.T_W_R = np.asarray(self.T_W_R, float).reshape(-1, 4, 4)
        if len(self.T_W_R) == 0:
            raise ValueError("a calibration sweep needs at least one pose")
        if not (np.isfinite(self.hold_s) and self.hold_s > 0):
            raise ValueError(f"calibration hold_s must be > 0 [s], got {self.hold_s}")

    def schedule(self, step_s: float) -> tuple[int, np.ndarray]:
        """The sweep's number of steps at step_s [s] and its target pose per step (n, 4, 4)."""
        per = max(int(np.ceil(self.hold_s / step_s)), 1)
        return per * len(self.T_W_R), np.repeat(self.T_W_R, per, axis=0)


def _interrupted(err: BaseException | None) -> bool:
    """A Ctrl-C, also when it arrived inside a compiled (numba) call: Python then raises a SystemError
    ("returned a result with an exception set") whose cause is the KeyboardInterrupt."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def _predicted(ctrl: TrackingController):
    """The pose the solver starts from: the controller's prediction (last command minus the estimated
    plant offset), as a tracker would use it."""
    T = ctrl.T_cmd.copy()
    T[:3, 3] = ctrl.predicted_center()
    return T


def _p(x, q):
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if len(x) else float("nan")


def summarize(r: DayResult) -> dict:
    """summary.json figures of a DayResult (definitions in the module docstring)."""
    a = r.arrays
    trk = r.tracking_mask()
    pe, ae = a["position_error_m"][trk], a["axis_error_rad"][trk]
    me = a["measurement_error_m"][a["meas_valid"] & ~a["meas_bad"] & (a["mode"] == "track")]
    tol = r.settings["controller"]["position_tolerance_m"]
    n = len(a["t_s"])
    step = r.settings["step_s"]
    return {
        "closed_loop": r.closed_loop,
        "finished": r.finished,
        "steps": int(n),
        "tracking_steps": int(trk.sum()),
        **({"calibration_steps": int(r.calibration_mask().sum())} if r.calibration_mask().any() else {}),
        "slewing_steps": int(((a["mode"] == "track") & a["rate_limited"]).sum()),
        "stowed_steps": int((a["mode"] == "stow").sum()),
        "simulated_time_s": float(n * step),
        "wall_time_s": round(r.wall_time_s, 3),
        "realtime_factor": float(n * step / r.wall_time_s) if r.wall_time_s > 0 else None,
        "position_error_p50_m": _p(pe, 50), "position_error_p95_m": _p(pe, 95),
        "position_error_max_m": float(np.nanmax(pe)) if np.isfinite(pe).any() else float("nan"),
        "axis_error_p95_rad": _p(ae, 95),
        "axis_error_max_rad": float(np.nanmax(ae)) if np.isfinite(ae).any() else float("nan"),
        "measurement_error_p50_m": _p(me, 50), "measurement_error_p95_m": _p(me, 95),
        "time_within_tolerance_fraction": float(np.mean(pe <= tol)) if len(pe) else float("nan"),
        "measurements_valid_fraction": float(a["meas_valid"][a["mode"] == "track"].mean()) if (a["mode"] == "track").any() else float("nan"),
        "measurements_used_fraction": float(a["meas_used"][trk].mean()) if trk.any() else float("nan"),
        "safe_fraction": float(a["safe"].mean()) if n else float("nan"),
        "left_safe_set": bool((~a["safe"]).any()),
        "fk_failures": int((~a["fk_converged"]).sum()),
        "n_events": len(r.events),
        "position_tolerance_m": tol,
        "measurement_tolerance_m": r.settings["controller"]["measurement_tolerance_m"],
    }

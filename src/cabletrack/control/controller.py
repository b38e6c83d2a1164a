"""The tracking controller: target pose -> nominal inverse kinematics -> rate-limited cable commands,
with the measured pose closing the loop on the five degrees of freedom that matter.

One call per control period (:meth:`TrackingController.step`):

1. Mode: ``stow`` when the sun is not trackable (night, low sun) or the wind is above the site's design
   wind (it stays stowed until the wind has been below 80 % of it for ``wind_resume_s``); else ``track``.
2. Measurement gating: a pose is used only when it is valid, its position sigma (square root of the
   largest eigenvalue of the covariance's translation block) is at most
   ``controller.max_measurement_sigma_m`` and it lies within ``controller.gate_position_m`` of the
   prediction (the last command plus the loop's estimate of the plant's offset). Several rejected poses
   in a row that agree with each other are taken as the truth (re-acquisition, an event). While
   measurements are missing the correction is held and an event says so.
3. Correction (closed loop only): position error e_p = target centre - measured centre (3) and axis
   error e_a = the rotation vector turning the measured axis onto the target axis (2 DOF, normal to
   the axis; spin about the axis is free), both taken against the last command minus the correction
   in it (the target it stood for), so that the winches' slew lag and the sun's motion during a step
   are not errors of the plant. PI law with the integral clamped to
   ``max_correction_m`` / ``max_correction_rad`` (anti-windup by clamping; the error is taken against
   the last command, so a rate-limited slew does not wind it up and the loop learns the plant's
   offset while slewing), c = kp e + I, I += min(ki dt, 0.5) e [1] (the cap keeps long control
   periods from making the discrete loop ring).
4. Commanded pose = target moved by c_p and turned by exp(c_a) about the receiver's centre; kept in the
   safe set (safety.clamp_to_safe, an event when clamped); nominal IK -> unstretched cable lengths.
5. Rate limits: the step from the last commanded lengths is scaled (one factor for all cables, so that
   the path stays a path of poses) to respect the winch speed and acceleration, and the commanded pose is
   moved only that fraction of the way.

6. Internal forces (both loops): 8 cables hold 6 degrees of freedom, so millimetre errors in the
   geometry change the tensions a lot (EA / L is about 0.4 N/um here) without moving the receiver. The
   winches' load cells close a guard loop in the null space of the wrench matrix: the tension error
   is e_0 = t_measured - t_set, t_set the load the cables now carry (-A t_measured) distributed
   nearest t_measured within the band [tension_min + half the nominal margin, tension_max]
   (``tension_setpoint``: e_0 is in the null space of the wrench matrix, and zero while every
   tension is in the band); the per-cable length offset is integrated, delta += g_t c e_0 (a cable
   pulling too hard is paid out), c = -dL0/dT the cables' compliance at fixed ends (the model's:
   L0 / (EA + T) for straight cables, the catenary's with sag; the wrench matrix likewise has the
   catenaries' end tangents). A length change along c e_0 changes the
   tensions by -e_0 and, to first order, not the pose (A e_0 = 0), so this loop and the pose loop do
   not fight ([2] sec. 8.3, hybrid position-force control).

7. Excitation (optional, ``excitation=TensionExcitation(...)``, for the robot's self-calibration): while
   tracking, the commanded tensions turn around a circle in the 2-D null space of the wrench matrix,
   ``dt = a N (cos phi, sin phi)`` scaled so that the largest cable's change is ``a`` (phi = 2 pi t /
   period; N the model's orthonormal null-space basis, kept continuous from step to step by the
   orthogonal Procrustes rotation onto the previous one), ramped in over ``ramp_s`` after each stow.
   The lengths are the nominal model's IK for the same pose holding ``t0 + dt`` (redistributed within
   the tension bounds, so a bound clips the change: ``CableRobotModel.ik(..., tension_change_n=)``):
   the pose's equilibrium is the same, but every cable's stretch and sag and every tower's load
   change, which tells the rope's EA from the length offset and a tower's stiffness from its exits.

The open loop is the same controller with ``closed_loop=False``: steps 2-3 are skipped (c = 0); the
tension loop (a winch-level function) stays.

References
----------
[1] K. J. Astrom, R. M. Murray, "Feedback Systems", Princeton University Press, 2008, sec. 10.4
    (integrator windup and its remedies).
[2] A. Pott, "Cable-Driven Parallel Robots: Theory and Application", Springer STAR 120, 2018, ch. 8
    (control: force and hybrid position-force control of redundant cable robots).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cabletrack.cdpr.drum import drum_from_plant
from cabletrack.cdpr.model import RobotModel, null_space_turn
from cabletrack.cdpr.statics import distribute_tensions, wind_force
from cabletrack.geometry import R_from_rvec, rvec_from_R

from .nominal import nominal_model
from .safety import check_pose, clamp_to_safe, interpolate_pose, stow_pose


MAX_STEP_GAIN = 0.5  # largest integral gain per control step (ki dt) [1]


@dataclass(frozen=True)
class Measurement:
    """A pose measurement. T_W_R (4, 4); covariance (6, 6) over (rotation vector, translation) or None;
    valid; reason ('' when valid)."""

    valid: bool
    T_W_R: np.ndarray
    covariance: np.ndarray | None = None
    reason: str = ""

    @property
    def sigma_position_m(self) -> float:
        """Square root of the largest eigenvalue of the translation covariance [m] (inf when unknown)."""
        if self.covariance is None or not np.all(np.isfinite(self.covariance)):
            return float("inf")
        return float(np.sqrt(max(np.linalg.eigvalsh(self.covariance[3:, 3:]).max(), 0.0)))


@dataclass(frozen=True)
class TensionExcitation:
    """The null-space excitation of the tensions while tracking (module docstring, 7): amplitude_n,
    the largest cable's tension change [N]; period_s, one turn around the null space [s]; ramp_s,
    the ramp-in after each stow [s]."""

    amplitude_n: float = 2000.0
    period_s: float = 600.0
    ramp_s: float = 120.0

    def __post_init__(self):
        if not (np.isfinite(self.amplitude_n) and self.amplitude_n > 0):
            raise ValueError(f"excitation amplitude_n must be a finite number > 0 [N], got {self.amplitude_n}")
        if not (np.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"excitation period_s must be a finite number > 0 [s], got {self.period_s}")
        if not (np.isfinite(self.ramp_s) and self.ramp_s >= 0):
            raise ValueError(f"excitation ramp_s must be a finite number >= 0 [s], got {self.ramp_s}")

    def check(self, plant) -> None:
        """ValueError unless the amplitude fits the plant's tension range (at most half of it)."""
        span = plant.cable.tension_max_n - plant.cable.tension_min_n
        if self.amplitude_n > 0.5 * span:
            raise ValueError(f"excitation amplitude {self.amplitude_n:.0f} N is more than half the cables' "
                             f"tension range ({plant.cable.tension_min_n:.0f} to {plant.cable.tension_max_n:.0f} N)")


@dataclass
class Event:
    """Something the operator should know: t_s [s from the run's start], kind, message."""

    t_s: float
    kind: str
    message: str


@dataclass(frozen=True)
class Command:
    """What the controller sends at one step.

    mode: 'track' or 'stow'; T_cmd (4, 4) the commanded pose (the nominal model's pose for the lengths);
    lengths_m (n,) unstretched cable lengths [m]; drum_angles_rad (n,) [rad]; tensions_n (n,) nominal [N];
    correction (6,) (position [m], axis rotation vector [rad]); rate_limited: the step was cut short;
    measurement_used: the measurement of this step closed the loop; events: new events;
    tension_change_n (n,) [N]: the excitation's planned tension change (zeros without one).
    """

    mode: str
    T_cmd: np.ndarray
    lengths_m: np.ndarray
    drum_angles_rad: np.ndarray
    tensions_n: np.ndarray
    correction: np.ndarray
    rate_limited: bool
    measurement_used: bool
    events: list = field(default_factory=list)
    tension_change_n: np.ndarray | None = None


def axis_error_vector(a_from, a_to) -> np.ndarray:
    """Rotation vector (3,) [rad] of the smallest rotation turning unit vector a_from onto a_to."""
    a, b = np.asarray(a_from, dtype=float), np.asarray(a_to, dtype=float)
    c = _cross3(a, b)
    s = np.linalg.norm(c)
    if s < 1e-15:
        return np.zeros(3)
    # geometry.axis_angle_error's angle, with the cross product just made
    return c / s * float(np.arctan2(np.linalg.norm(c, axis=-1), np.einsum("...i,...i->...", a, b)))


def _cross3(a, b) -> np.ndarray:
    """np.cross of two 3-vectors (the same products and differences), without its axis handling
    (15 us a call, twice a control step)."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


class TrackingController:
    """The tracker (see the module docstring). plant: the nominal Plant; closed_loop: use measurements;
    model: the nominal model, a :class:`cabletrack.cdpr.RobotModel` (default: ``nominal_model(plant)``,
    the one place that chooses it: the catenary); check_lengths: include the drums' length range in
    the safe set; wind_resume_s: calm time before leaving a wind stow [s]."""

    def __init__(self, plant, *, closed_loop: bool = True, model: RobotModel | None = None,
                 check_lengths: bool = True, wind_resume_s: float = 600.0, reacquire_after: int = 6,
                 tension_gain: float = 0.5, excitation: TensionExcitation | None = None):
        self.plant = plant
        self.cfg = plant.controller
        self.closed_loop = closed_loop
        self.model = nominal_model(plant) if model is None else model
        self.force_W = np.zeros(3)  # the wind's drag on the commanded pose [N], fed forward to the IK
        self.check_lengths = check_lengths
        self.wind_resume_s = wind_resume_s
        self.reacquire_after = reacquire_after
        self.v_max = plant.winch.max_speed_m_s
        self.a_max = plant.winch.max_accel_m_s2
        self.drum = drum_from_plant(plant)  # lengths <-> drum angles, through the rope's layers
        T0 = stow_pose(plant)
        ik = self.model.ik(T0, self.force_W)
        self.T_cmd = T0
        self.T_safe = T0
        self.lengths = ik.unstretched_lengths
        self.velocity = np.zeros(len(self.lengths))
        self.I_p = np.zeros(3)
        self.I_a = np.zeros(3)
        self.c = np.zeros(6)
        self.spin_rad = 0.0  # a turn about the target's axis in every tracking command [rad] (replace_model)
        self.t_last = None
        self.wind_stowed = False
        self.calm_since = None
        self.missing_since = None
        self.rejected: list[np.ndarray] = []
        self.rate_limited = False
        self.clamped = False
        self.tension_gain = tension_gain
        self.delta = np.zeros(len(self.lengths))
        if excitation is not None:
            excitation.check(plant)
        self.excitation = excitation
        self.dither = np.zeros(len(self.lengths))  # the excitation's length change [m]
        self._excite_gain = 0.0
        self._null_prev = None

    # ------------------------------------------------------------------------------------------
    def predicted_center(self) -> np.ndarray:
        """Where the loop expects the receiver: the last command minus the estimated plant offset."""
        return self.T_cmd[:3, 3] - self.I_p

    def _gate(self, t_s, meas: Measurement | None, events) -> Measurement | None:
        why = None
        if meas is None:
            why = "no measurement"
        elif not meas.valid:
            why = f"invalid pose ({meas.reason})" if meas.reason else "invalid pose"
        elif meas.sigma_position_m > self.cfg.max_measurement_sigma_m:
            why = (f"position sigma {meas.sigma_position_m * 1e3:.1f} mm above "
                   f"{self.cfg.max_measurement_sigma_m * 1e3:.1f} mm")
        else:
            dist = float(np.linalg.norm(meas.T_W_R[:3, 3] - self.predicted_center()))
            if dist > self.cfg.gate_position_m:
                p = meas.T_W_R[:3, 3]
                self.rejected.append(p)
                recent = np.array(self.rejected[-self.reacquire_after:])
                if (len(recent) >= self.reacquire_after
                        and np.max(np.linalg.norm(recent - recent.mean(axis=0), axis=1)) < 0.25 * self.cfg.gate_position_m):
                    events.append(Event(t_s, "reacquired", f"{len(recent)} consistent poses {dist * 1e3:.0f} mm "
                                                           "from the prediction: taken as the truth"))
                    # re-initialise the plant-offset estimate from the new evidence (prediction = it)
                    self.I_p = _clip_norm(self.T_cmd[:3, 3] - p, self.cfg.max_correction_m)
                    self.rejected.clear()
                else:
                    why = f"{dist * 1e3:.0f} mm from the prediction (gate {self.cfg.gate_position_m * 1e3:.0f} mm)"
        if why is None:
            if self.missing_since is not None:
                events.append(Event(t_s, "measurement-back",
                                    f"measurements used again after {t_s - self.missing_since:.0f} s"))
                self.missing_since = None
            self.rejected.clear()
            return meas
        if self.missing_since is None:
            self.missing_since = t_s
            events.append(Event(t_s, "measurement-missing", f"{why}: holding the last correction"))
        return None

    def _correct(self, dt, target, meas: Measurement | None) -> bool:
        if not self.closed_loop or meas is None:
            return False
        # The error the correction would leave if the last command had been its full target: the
        # plant's offset from its command (measured - commanded), plus the correction in it. This
        # keeps the slew lag (rate limits) and the sun's motion between steps out of the loop.
        a_t = target[:3, 2]
        e_p = (self.T_cmd[:3, 3] - meas.T_W_R[:3, 3]) - self.c[:3]
        e_a = axis_error_vector(meas.T_W_R[:3, 2], self.T_cmd[:3, 2]) - self.c[3:]
        e_a -= np.dot(e_a, a_t) * a_t
        cfg = self.cfg
        # The error is taken against the last command, so a rate-limited slew does not wind the
        # integral up: it keeps integrating (and learns the plant's offset on the way); the clamps
        # bound it ([1] sec. 10.4).
        # Per-step integral gain ki dt, capped at MAX_STEP_GAIN so that a long control period (60 s
        # image-mode runs) does not make the discrete loop ring (poles of [[-(kp+g), 1], [-g, 1]]).
        g = min(cfg.ki_per_s * dt, MAX_STEP_GAIN)
        self.I_p = _clip_norm(self.I_p + g * e_p, cfg.max_correction_m)
        self.I_a = _clip_norm(self.I_a + g * e_a, cfg.max_correction_rad)
        self.I_a -= np.dot(self.I_a, a_t) * a_t  # spin about the axis is free: no correction there
        c_p = _clip_norm(cfg.kp * e_p + self.I_p, cfg.max_correction_m)
        c_a = _clip_norm(cfg.kp * e_a + self.I_a, cfg.max_correction_rad)
        self.c = np.concatenate([c_p, c_a])
        return True

    def _wind_mode(self, t_s, wind_m_s, events) -> None:
        design = self.plant.site.design_wind_m_s
        if wind_m_s is None or not np.isfinite(wind_m_s):
            return
        if wind_m_s > design and not self.wind_stowed:
            self.wind_stowed = True
            self.calm_since = None
            events.append(Event(t_s, "stow-wind", f"wind {wind_m_s:.1f} m/s above the design {design:.0f} m/s: stowing"))
        elif self.wind_stowed:
            if wind_m_s < 0.8 * design:
                self.calm_since = t_s if self.calm_since is None else self.calm_since
                if t_s - self.calm_since >= self.wind_resume_s:
                    self.wind_stowed = False
                    events.append(Event(t_s, "resume-wind", f"wind below {0.8 * design:.0f} m/s for "
                                                            f"{self.wind_resume_s:.0f} s: tracking again"))
            else:
                self.calm_since = None

    # ------------------------------------------------------------------------------------------
    def replace_model(self, model: RobotModel) -> bool:
        """Continue with another model of the plant (an identified one) without a jump of the drums.

        The commanded lengths stay what they are: the commanded pose becomes the new model's pose
        for them (its forward kinematics), its own IK's lengths there with the rest in the tension
        offset, and the loop's correction moves with the commanded pose, so the error the loop sees
        is unchanged and its integral keeps only what the new model still gets wrong. (At a settled
        loop T_cmd = target + I and the plant sits at the target; I' = I + FK_new(L) - T_cmd =
        FK_new(L) - target, near zero for a good model.) The open loop has no correction to move: its
        next steps go, within the rate limits, where the new model puts the target. The spin about the
        axis, free for the optics, is kept where the new model sees it (``spin_rad``): a model whose
        exits differ by millimetres puts the held lengths at a spin a few milliradians off, and
        commanding the old spin would turn the drums by centimetres in one step (seen on the twin's
        live run: 20 mm). Returns False (and keeps the old model) when the new model finds no
        equilibrium at these lengths."""
        out = self.lengths + self.delta
        res, info = model.fk(out, self.force_W, self.T_cmd)
        if not bool(info.converged):
            return False
        T_new = res.T_W_R
        ik = model.ik(T_new, self.force_W)
        a_t = self.T_cmd[:3, 2]
        shift_a = axis_error_vector(self.T_cmd[:3, 2], T_new[:3, 2])
        # the turn about the new axis left once the old axis is turned onto it: the spin's change
        rest = T_new[:3, :3] @ (R_from_rvec(shift_a) @ self.T_cmd[:3, :3]).T
        self.spin_rad += float(np.dot(rvec_from_R(rest), T_new[:3, 2]))
        shift_a -= np.dot(shift_a, a_t) * a_t  # spin about the axis is free: never a correction
        shift_p = T_new[:3, 3] - self.T_cmd[:3, 3]
        if self.closed_loop:  # the open loop has no correction: there the new model moves the receiver
            self.I_p, self.I_a = self.I_p + shift_p, self.I_a + shift_a
            self.c = self.c + np.concatenate([shift_p, shift_a])
        self.model, self.T_cmd, self.T_safe = model, T_new, T_new
        self.lengths = ik.unstretched_lengths
        self.delta = out - self.lengths
        return True

    def regulate_tensions(self, tensions_n) -> None:
        """The null-space tension loop (module docstring, 6) from load-cell tensions (n,) [N]."""
        if tensions_n is None or self.tension_gain <= 0:
            return
        t = np.asarray(tensions_n, dtype=float)
        if t.shape != self.delta.shape or not np.all(np.isfinite(t)):
            return
        A = self.model.wrench_matrix(self.T_cmd)
        e0 = t - self.tension_setpoint(A, t)
        c = self.model.compliance(self.T_cmd, self.lengths)
        self.delta = self.delta + self.tension_gain * c * e0

    def tension_setpoint(self, A, t) -> np.ndarray:
        """Tensions (n,) [N] the loop steers the measured ones t (n,) to: the distribution of the load the
        cables now carry (w = -A t) nearest t itself within the guard band [tension_min + half the
        nominal model's margin, tension_max] (else [tension_min, tension_max]). It differs from t by a
        null-space vector only (A t_set = A t), so the receiver does not move, and it equals t while
        every tension is inside the band: the loop is a guard that acts only when a cable nears slack
        or overload. Steering continuously toward the plan t_plan instead (t - N N^T (t - t_plan)) moved
        the receiver by centimetres at low sun on the catenary twin and made the loops diverge
        (2026-12-21 afternoon): the length change c e_0 is only null if the compliance c is right, and
        a sagging cable's compliance goes with 1/T^3, so at low tension the model's is far off."""
        cable = self.plant.cable
        floor = cable.tension_min_n + 0.5 * float(self.model.tension_margin_n)
        if floor <= t.min() and t.max() <= cable.tension_max_n:
            return t
        w = -A @ t
        for lo in dict.fromkeys((floor, cable.tension_min_n)):
            res = distribute_tensions(A, w, lo, cable.tension_max_n, t_ref=t)
            if res.feasible:
                return res.tensions
        return t

    def retension(self, tensions_n) -> np.ndarray:
        """The winches' inner tension loop between two control periods: update the null-space length
        offset from load-cell tensions (n,) [N] and return the new commanded lengths (n,) [m] for the
        same commanded pose."""
        self.regulate_tensions(tensions_n)
        return self.lengths + self.delta + self.dither

    def step(self, t_s: float, target_T_W_R, trackable: bool, measurement: Measurement | None = None,
             wind_W=None, tensions_n=None) -> Command:
        """One control period at time t_s [s] (monotonic): see the module docstring.

        target_T_W_R (4, 4): the aim pose; trackable: whether the sun may be tracked now; measurement:
        the pose measured since the last step (None: none); wind_W: (3,) anemometer reading [m/s] in W
        (its speed decides a wind stow; its drag on the commanded pose enters the inverse kinematics, a
        feedforward that keeps the tensions within their bounds in a gust);
        tensions_n: (n,) load-cell tensions since the last step [N] (None: no tension loop this step).
        """
        events: list[Event] = []
        self.regulate_tensions(tensions_n)
        dt = self.cfg.step_s if self.t_last is None else max(t_s - self.t_last, 1e-9)
        self.t_last = t_s
        wind_m_s = None
        if wind_W is not None:
            wind_W = np.asarray(wind_W, dtype=float)
            wind_m_s = float(np.linalg.norm(wind_W))
            self.force_W = wind_force(self.plant, self.T_cmd[:3, 2], wind_W)
        self._wind_mode(t_s, wind_m_s, events)
        track = bool(trackable) and not self.wind_stowed
        used = False
        if track:
            target = np.asarray(target_T_W_R, dtype=float)
            if self.closed_loop:
                used = self._correct(dt, target, self._gate(t_s, measurement, events))
            desired = target.copy()
            desired[:3, 3] = target[:3, 3] + self.c[:3]
            spin = R_from_rvec(self.spin_rad * target[:3, 2]) if self.spin_rad else np.eye(3)
            desired[:3, :3] = R_from_rvec(self.c[3:]) @ spin @ target[:3, :3]
            mode = "track"
        else:
            desired = stow_pose(self.plant)
            mode = "stow"
            if self.missing_since is not None:
                self.missing_since = None
        desired, s, chk = clamp_to_safe(self.model, self.T_safe, desired, self.force_W, check_lengths=self.check_lengths)
        if s < 1.0 and not self.clamped:
            events.append(Event(t_s, "clamped", f"{mode} pose unsafe ({chk.reason}): clamped to the nearest "
                                                 f"safe pose, {s:.0%} of the way from the last safe command"))
        self.clamped = s < 1.0
        T_new, lengths, tensions, limited = self._rate_limit(dt, desired)
        self.rate_limited = limited
        self.T_cmd, self.lengths = T_new, lengths
        # the desired pose was checked by clamp_to_safe; a rate-limited one in between is checked here
        if (not limited and chk.safe) or check_pose(self.model, T_new, self.force_W, check_lengths=self.check_lengths).safe:
            self.T_safe = T_new
        change = self._excite(t_s, dt, T_new, lengths, tensions, mode)
        if change is not None:
            tensions = tensions + change
        out = lengths + self.delta + self.dither
        return Command(mode, T_new, out, self.drum.angle_from_length(out), tensions, self.c.copy(), limited, used, events,
                       np.zeros(len(out)) if change is None else change)

    def _excite(self, t_s, dt, T, lengths, tensions, mode):
        """The excitation's length change (self.dither) at the commanded pose T; returns the planned
        tension change (n,) [N] or None (module docstring, 7)."""
        ex = self.excitation
        if ex is None or mode != "track":
            self.dither = np.zeros(len(lengths))
            self._excite_gain = 0.0
            self._null_prev = None
            return None
        self._excite_gain = 1.0 if ex.ramp_s == 0 else min(1.0, self._excite_gain + dt / ex.ramp_s)
        N = self.model.null_space(T)
        if N.shape[1] == 0:
            self.dither = np.zeros(len(lengths))
            return None
        if self._null_prev is not None and self._null_prev.shape == N.shape:
            U, _, Vt = np.linalg.svd(N.T @ self._null_prev)  # orthogonal Procrustes: N R nearest the last basis
            N = N @ (U @ Vt)
        self._null_prev = N
        v = null_space_turn(N, 2 * np.pi * t_s / ex.period_s)
        if v is None:
            self.dither = np.zeros(len(lengths))
            return None
        r = self.model.ik(T, self.force_W, tension_change_n=self._excite_gain * ex.amplitude_n * v)
        self.dither = np.asarray(r.unstretched_lengths, float) - lengths
        return np.asarray(r.tensions, float) - tensions

    def _rate_limit(self, dt, desired):
        ik = self.model.ik(desired, self.force_W)
        v_d = (ik.unstretched_lengths - self.lengths) / dt
        lo, hi = 0.0, 1.0
        for vd, v in zip(v_d.tolist(), np.asarray(self.velocity, dtype=float).tolist()):  # floats: 8 cables
            if abs(vd) < 1e-12:
                continue
            hi = min(hi, self.v_max / abs(vd))
            a, b = sorted(((v - self.a_max * dt) / vd, (v + self.a_max * dt) / vd))
            lo, hi = max(lo, a), min(hi, b)
        s = float(np.clip(hi if hi >= lo else lo, 0.0, 1.0))
        if s >= 1.0 - 1e-9:
            self.velocity = v_d
            return desired, ik.unstretched_lengths, ik.tensions, False
        T = interpolate_pose(self.T_cmd, desired, s)
        ik = self.model.ik(T, self.force_W)
        self.velocity = (ik.unstretched_lengths - self.lengths) / dt
        return T, ik.unstretched_lengths, ik.tensions, True


def _clip_norm(v, limit):
    n = float(np.linalg.norm(v))
    return v if n <= limit else v * (limit / n)

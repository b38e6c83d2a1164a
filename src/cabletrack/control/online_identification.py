"""Online self-calibration: the robot's parameters identified from the day's own tracking, and the
controller's model replaced by the identified one while it tracks (issue 20, "online, as an option").

While the receiver tracks, :class:`OnlineIdentifier` keeps one sample (the measured pose with its
covariance, the lengths the drums paid out, the load cells, the cables' temperature) every
``sample_every_s``; every ``every_s`` of tracking it fits ``cdpr.identify.identify`` on what it has
(thinned evenly to ``max_samples``) and offers the identified model. The update is taken only when
it fits the samples better than the model in use: its length residuals' rms below the current
model's on the same samples, a fit that did not fail (one that ran out of its ``max_nfev`` evaluations
is judged by its residuals too), and every estimate within ``max_prior_sigmas`` of the
build tolerances (a fit that needs a 5 sigma tower is one the cameras' bias pulled, not a tower).
The fit estimates the cameras' calibration errors with the robot (``pose.camera_pose_errors``, as
``cdpr identify``), so that their bias on the measured poses is not taken for the robot's; a model
is judged with the cameras' errors its fit found (the model in use with those of its own fit).
:meth:`TrackingController.replace_model` then swaps it in without a jump of the drums.

What the closed loop gains is small (its integral already holds the model's error); what it is for
is the fallback: the correction the loop must hold shrinks to what the identified model still gets
wrong, so a camera outage, or a night without the cameras, starts from a better open loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cabletrack.cdpr.identify import (Identification, Samples, camera_parameter_names, identified_model, identify,
                                     parameter_names, predict_lengths)

from cabletrack.pose.sensitivity import camera_pose_errors

from .nominal import home_lengths


@dataclass(frozen=True)
class OnlineIdentificationConfig:
    """every_s: tracking time between fits [s]; sample_every_s: one sample per this much tracking [s];
    min_samples / max_samples: fit only with at least this many, thinned evenly to at most this many;
    max_nfev: the fit's evaluations; max_prior_sigmas: the largest estimate accepted, in prior sigmas;
    camera_errors: estimate the cameras' calibration errors too, under a prior of
    camera_rotation_sigma_rad and camera_position_sigma_m per axis."""

    every_s: float = 3600.0
    sample_every_s: float = 60.0
    min_samples: int = 40
    max_samples: int = 150
    max_nfev: int = 15
    max_prior_sigmas: float = 4.0
    camera_errors: bool = True
    camera_rotation_sigma_rad: float = 1e-4
    camera_position_sigma_m: float = 3e-3

    def __post_init__(self):
        for name in ("every_s", "sample_every_s", "max_prior_sigmas", "camera_rotation_sigma_rad",
                     "camera_position_sigma_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"online identification: {name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.min_samples, int) and isinstance(self.max_samples, int)
                and 2 <= self.min_samples <= self.max_samples):
            raise ValueError(f"online identification: need integers 2 <= min_samples <= max_samples, got "
                             f"{self.min_samples!r}, {self.max_samples!r}")


@dataclass(frozen=True)
class OnlineUpdate:
    """One fit: accepted (the model is better), reason (why or why not), model (the identified
    RobotModel, None when not accepted), identification, rms of the length residuals of the model in
    use and of the identified one on the same samples [mm], the samples used."""

    accepted: bool
    reason: str
    model: object | None
    identification: Identification | None
    rms_before_mm: float
    rms_after_mm: float
    n_samples: int


@dataclass
class OnlineIdentifier:
    """Samples of the tracking and the fits (module docstring). plant: the nominal Plant;
    kinematics/towers: the cable and tower models of the fit and of the identified model;
    home_lengths_m: the drums' lengths at homing (default: the nominal model's at the stow pose,
    where the plant homes); cameras: the CameraModels the poses are measured with (default the
    plant's), for their errors' effect on the poses."""

    plant: object
    kinematics: str = "catenary"
    towers: str = "rigid"
    config: OnlineIdentificationConfig = OnlineIdentificationConfig()
    home_lengths_m: np.ndarray | None = None
    cameras: list | None = None
    updates: list = field(default_factory=list)
    _rows: list = field(default_factory=list, repr=False)
    _last_sample_s: float = field(default=-np.inf, repr=False)
    _tracked_s: float = field(default=0.0, repr=False)
    _last_fit_at_s: float = field(default=0.0, repr=False)
    _theta: np.ndarray | None = field(default=None, repr=False)  # the parameters of the model in use

    def __post_init__(self):
        if self.home_lengths_m is None:
            self.home_lengths_m = home_lengths(self.plant, self.kinematics, towers=self.towers)

    @property
    def n_samples(self) -> int:
        return len(self._rows)

    def offer(self, t_s: float, dt_s: float, T_W_R, covariance, lengths_m, tensions_n, temperature_c) -> bool:
        """One tracking step of dt_s [s] at t_s [s]: its measured pose (4, 4) with covariance (6, 6),
        the drums' lengths (m,) [m], the load cells (m,) [N] and the cables' temperature [degC] (NaN
        if unknown). Kept when sample_every_s has passed and all of it is finite; returns whether."""
        self._tracked_s += max(float(dt_s), 0.0)
        if t_s - self._last_sample_s < self.config.sample_every_s:
            return False
        cov = np.asarray(covariance, float) if covariance is not None else None
        t = np.asarray(tensions_n, float)
        if cov is None or not np.all(np.isfinite(cov)) or not np.all(np.isfinite(t)) or np.any(t <= 0):
            return False
        self._rows.append((np.array(T_W_R, float), cov, np.array(lengths_m, float), t, float(temperature_c)))
        self._last_sample_s = t_s
        return True

    def due(self) -> bool:
        """every_s of tracking since the last fit, and enough samples."""
        return (self._tracked_s - self._last_fit_at_s >= self.config.every_s
                and self.n_samples >= self.config.min_samples)

    def samples(self) -> Samples:
        """What a fit would use: the samples so far, thinned evenly to max_samples."""
        rows = self._rows
        if len(rows) > self.config.max_samples:
            rows = [rows[i] for i in np.linspace(0, len(rows) - 1, self.config.max_samples).round().astype(int)]
        T, cov, L, F, temp = (np.array(c) for c in zip(*rows))
        return Samples(T, L, F, self.home_lengths_m, pose_covariance=cov, temperature_c=temp)

    def begin_fit(self) -> "FitJob":
        """What the next fit needs (the samples so far, the model in use), counted as the fit's start:
        run it with :func:`run_fit` (here or in another process) and give the outcome to
        :meth:`finish_fit`."""
        self._last_fit_at_s = self._tracked_s
        return FitJob(self.plant, self.samples(), self.kinematics, self.towers, self.config, self._theta,
                      self.cameras)

    def finish_fit(self, job: "FitJob", outcome: "FitOutcome") -> OnlineUpdate:
        """Judge a fit's outcome against the model in use (module docstring) and record it."""
        s, ident = job.samples, outcome.identification
        if ident is None:  # the run goes on with the model it has
            upd = OnlineUpdate(False, f"the fit failed: {outcome.error}", None, None, np.nan, np.nan, s.n)
            self.updates.append(upd)
            return upd
        rms_before, rms_after = outcome.rms_before_mm, outcome.rms_after_mm
        worst = float(np.max(np.abs(ident.estimate) / ident.prior_sigma))
        if ident.info["status"] < 0:  # 0 is max_nfev reached: judged by its residuals like the rest
            why = f"the fit failed ({ident.info['message']})"
        elif worst > self.config.max_prior_sigmas:
            why = (f"an estimate {worst:.1f} prior sigmas from the nominal plant (limit "
                   f"{self.config.max_prior_sigmas:g}): not taken")
        elif not rms_after < rms_before:
            why = f"no better than the model in use ({rms_after:.2f} against {rms_before:.2f} mm rms)"
        else:
            why = ""
        model = None if why else identified_model(self.plant, ident, kinematics=self.kinematics, towers=self.towers,
                                                  home_lengths_m=self.home_lengths_m)
        upd = OnlineUpdate(not why, why or f"length residuals {rms_before:.2f} -> {rms_after:.2f} mm rms on "
                                              f"{s.n} samples", model, ident, rms_before, rms_after, s.n)
        if upd.accepted:
            self._theta = ident.estimate
        self.updates.append(upd)
        return upd

    def adopt(self, ident: Identification) -> None:
        """Continue from a model identified earlier (a file's, or the telemetry's last at a restart):
        ``ident`` becomes the model in use that fits are judged against (the controller is given its
        model, ``identified_model``, by the caller). Raises ValueError when ``ident`` is not of this
        plant's and this identifier's parameters."""
        names, _ = parameter_names(self.plant, towers=self.towers)
        if list(ident.names[:len(names)]) != list(names):
            raise ValueError(f"the identified model's parameters are not this plant's with towers {self.towers!r} "
                             f"({len(ident.names)} parameters, {ident.names[:2]} ...)")
        theta = np.asarray(ident.estimate[:len(names)], float)
        if self.config.camera_errors:  # the cameras' errors its fit found, where they are this run's cameras
            cams = self.cameras if self.cameras is not None else self.plant.cameras
            cam_names = camera_parameter_names([c.name for c in cams])
            tail = (np.asarray(ident.estimate[len(names):], float) if list(ident.names[len(names):]) == cam_names
                    else np.zeros(len(cam_names)))
            theta = np.concatenate([theta, tail])
        self._theta = theta

    def fit(self) -> OnlineUpdate:
        """Identify on the samples and judge the result against the model in use, here and now."""
        job = self.begin_fit()
        return self.finish_fit(job, run_fit(job))


@dataclass(frozen=True)
class FitJob:
    """One fit's inputs, all picklable (a fit may run in another process): the plant, the samples,
    the cable and tower models, the config, the parameters of the model in use (None: nominal) and the
    cameras the poses were measured with (None: the plant's)."""

    plant: object
    samples: Samples
    kinematics: str
    towers: str
    config: OnlineIdentificationConfig
    theta_before: np.ndarray | None
    cameras: list | None = None


@dataclass(frozen=True)
class FitOutcome:
    """What :func:`run_fit` found: the identification (None when the fit failed, ``error`` says why)
    and the rms of the length residuals of the model in use and of the identified one [mm]."""

    identification: Identification | None
    error: str
    rms_before_mm: float
    rms_after_mm: float


def run_fit(job: FitJob) -> FitOutcome:
    """The fit of a :class:`FitJob` (``cdpr.identify`` with the cameras' errors when configured) and
    both models' residuals on its samples, each with the cameras' errors its own fit found."""
    s, c = job.samples, job.config
    try:
        errors = (camera_pose_errors(job.plant, s.T_W_R, rotation_rad=c.camera_rotation_sigma_rad,
                                     position_m=c.camera_position_sigma_m, cameras=job.cameras)
                  if c.camera_errors else None)
        ident = identify(job.plant, s, kinematics=job.kinematics, towers=job.towers, max_nfev=c.max_nfev,
                         pose_errors=errors)
    except (ValueError, np.linalg.LinAlgError) as err:
        return FitOutcome(None, str(err), np.nan, np.nan)
    before = job.theta_before if job.theta_before is not None else np.zeros(len(ident.estimate))
    rms = lambda th: float(1e3 * np.sqrt(np.mean(np.subtract(*predict_lengths(  # noqa: E731
        job.plant, th, s, kinematics=job.kinematics, towers=job.towers, pose_errors=errors)) ** 2)))
    return FitOutcome(ident, "", rms(before), rms(ident.estimate))

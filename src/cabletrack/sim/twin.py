"""The digital twin's true plant: the nominal plant with the errors a real one has, and its weather.

What the controller believes is the nominal plant (the TOML file). The world is a :class:`TruePlant`
drawn from stated distributions with a seed (:class:`TwinErrors`): tower exit points, cable stiffness
EA, linear mass, drum radii, a homing offset per cable, the cables' thermal elongation over the day,
hose loads that differ from the model, and the cameras' calibration errors. Where the receiver really
is comes from the forward kinematics of the true plant for the commanded drum angles, under the true
loads (weight, true hoses, wind).

Distributions (all independent, seeded): exit points uniform in a ball of radius ``exit_point_max_m``;
EA, linear mass, drum radius: uniform relative errors in +-``*_rel``; homing offset uniform in
+-``homing_max_m``; hose forces: each component scaled by 1 + uniform(+-``hose_rel``); camera
positions N(0, ``camera_position_sigma_m``) per axis, orientations N(0, ``camera_rotation_sigma_rad``)
per axis (left perturbation of T_C_W).

Wind: a mean speed and direction plus gusts as a first-order (Ornstein-Uhlenbeck) filtered noise per
component, time constant L_u / U, standard deviations I_u U (along) and 0.8 I_u U (across) [1]; the
drag on the receiver is ``cabletrack.cdpr.wind_force`` (cross-flow principle [2]: the wind across the
axis on the side, the wind along it on the end face; rho from the site's pressure and temperature).

References
----------
[1] E. Simiu, R. H. Scanlan, "Wind Effects on Structures", 3rd ed., Wiley, 1996, ch. 2 (turbulence
    intensity, integral length scales, spectra; the first-order process matches the von Karman
    spectrum's low-frequency end).
[2] S. F. Hoerner, "Fluid-Dynamic Drag", Hoerner Fluid Dynamics, 1965, ch. 3 (cross-flow principle for
    inclined cylinders).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from cabletrack.cdpr.model import KINEMATICS, CableRobotModel
from cabletrack.cdpr.statics import wind_force
from cabletrack.control.nominal import home_lengths
from cabletrack.geometry import R_from_rvec

__all__ = ["TwinErrors", "WindSpec", "TruePlant", "wind_series", "cable_temperature_c"]



@dataclass(frozen=True)
class TwinErrors:
    """Sizes of the true plant's deviations from the nominal one (see the module docstring)."""

    exit_point_max_m: float = 0.05
    ea_rel: float = 0.20
    linear_mass_rel: float = 0.10
    drum_radius_rel: float = 0.002
    homing_max_m: float = 0.005
    hose_rel: float = 0.30
    camera_position_sigma_m: float = 0.003
    camera_rotation_sigma_rad: float = 1e-4
    temperature_amplitude_k: float = 6.0
    temperature_offset_k: float | None = None  # mean cable temperature minus the calibration one; None: seasonal

    def __post_init__(self):
        for k, v in asdict(self).items():
            if v is not None and (not np.isfinite(v) or v < 0):
                raise ValueError(f"TwinErrors.{k} must be a finite number >= 0, got {v}")

    @classmethod
    def none(cls) -> "TwinErrors":
        """A twin identical to the nominal plant (for tests: the loop's limit case)."""
        return cls(0, 0, 0, 0, 0, 0, 0, 0, 0, 0.0)


@dataclass(frozen=True)
class WindSpec:
    """mean_m_s: mean speed at receiver height [m/s]; direction_deg: where it blows FROM, east of north
    [deg]; turbulence_intensity: I_u [1]; length_scale_m: along-wind integral length scale L_u [m]."""

    mean_m_s: float = 5.0
    direction_deg: float = 300.0  # prevailing north-westerly (cierzo) of the Ebro valley
    turbulence_intensity: float = 0.2
    length_scale_m: float = 60.0

    def __post_init__(self):
        if not (self.mean_m_s >= 0 and np.isfinite(self.mean_m_s)):
            raise ValueError(f"wind mean_m_s must be >= 0, got {self.mean_m_s}")
        if not 0 <= self.turbulence_intensity < 1:
            raise ValueError(f"turbulence_intensity must be in [0, 1), got {self.turbulence_intensity}")
        if self.length_scale_m <= 0:
            raise ValueError(f"length_scale_m must be > 0, got {self.length_scale_m}")


def wind_series(spec: WindSpec, t_s, rng: np.random.Generator) -> np.ndarray:
    """Horizontal wind velocity (n, 3) [m/s] in W at times t_s (n,) [s] (increasing), with gusts.

    Exact discretisation of the Ornstein-Uhlenbeck process: x_k+1 = a x_k + sqrt(1 - a^2) sigma n_k,
    a = exp(-dt / tau), tau = L_u / U ([1] ch. 2), started in its stationary distribution.
    """
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    frm = np.radians(spec.direction_deg)
    along = -np.array([np.sin(frm), np.cos(frm), 0.0])  # blows toward the opposite of where it comes from
    across = np.array([-along[1], along[0], 0.0])
    U = spec.mean_m_s
    if U == 0 or n == 0:
        return np.zeros((n, 3))
    tau = spec.length_scale_m / U
    sig = np.array([1.0, 0.8]) * spec.turbulence_intensity * U
    x = np.empty((n, 2))
    x[0] = rng.standard_normal(2) * sig
    dt = np.diff(t, prepend=t[0])
    a = np.exp(-dt / tau)
    noise = rng.standard_normal((n, 2))
    for k in range(1, n):
        x[k] = a[k] * x[k - 1] + np.sqrt(1 - a[k] ** 2) * sig * noise[k]
    return (U + x[:, :1]) * along + x[:, 1:] * across


def cable_temperature_c(plant, times, errors: TwinErrors) -> np.ndarray:
    """Cable temperature (n,) [degC] over the day: a seasonal mean plus a daily cosine peaking at 15:00
    local solar time (sun-warmed steel; amplitude ``errors.temperature_amplitude_k``)."""
    idx = pd.DatetimeIndex(times)
    doy = idx.day_of_year.to_numpy()
    hour_solar = ((idx.hour + idx.minute / 60 + idx.second / 3600).to_numpy()
                  + plant.site.longitude_deg / 15.0) % 24
    if errors.temperature_offset_k is None:
        seasonal = 9.0 * np.cos(2 * np.pi * (doy - 200) / 365.25)  # Navarra: about +-9 K around the mean
    else:
        seasonal = errors.temperature_offset_k
    return (plant.site.temperature_c + seasonal
            + errors.temperature_amplitude_k * np.cos(2 * np.pi * (hour_solar - 15.0) / 24.0))


class TruePlant:
    """The world of the twin: a nominal plant plus seeded errors.

    plant: the nominal Plant; errors: TwinErrors; rng: numpy Generator (the errors are drawn at once,
    so the same seed gives the same true plant).

    kinematics: 'catenary' (default: cabletrack.cdpr's elastic catenary with pulleys, every cable with
    its own EA and linear mass) or 'straight' (cdpr's straight elastic cables with the same pulleys:
    no sag, faster). Both are ``cabletrack.cdpr.CableRobotModel`` on a Plant with the true exit points
    and hoses (``true_plant``), so the load wrench and the pulleys are cdpr's in both.

    Attributes (arrays over cables or cameras): exit_points_m (n, 3) [m], ea_n (n,) [N],
    linear_mass_kg_per_m (n,) [kg/m] (the straight-cable model has no sag and ignores it),
    drum_radius_m (n,) [m], homing_offset_m (n,) [m], hose_forces_W (h, 3) [N],
    camera_T_C_W (c, 4, 4) true extrinsics; calibrated ones are the plant's.

    towers: 'rigid' (default: the figures of docs/simulation.md) or 'compliant': the true towers
    deflect under their cables (cdpr.supports), each with its E I, E A and guys scaled by its own
    factor ``1 + tower_stiffness_rel * U(-1, 1)`` (tower_stiffness (k,), drawn after every other
    error, so that the rest of the true plant is the same for the same seed); the nominal model
    (``control.nominal_model(..., towers=)``) has the plant file's values.
    """

    def __init__(self, plant, errors: TwinErrors = TwinErrors(), rng: np.random.Generator | None = None, *,
                 kinematics: str = "catenary", towers: str = "rigid", tower_stiffness_rel: float = 0.2):
        rng = np.random.default_rng(0) if rng is None else rng
        self.plant, self.errors = plant, errors
        n = len(plant.cables)
        d = rng.standard_normal((n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        radius = errors.exit_point_max_m * rng.uniform(0, 1, n) ** (1 / 3)  # uniform in the ball
        self.exit_offsets_m = d * radius[:, None]
        self.exit_points_m = plant.exit_points_m + self.exit_offsets_m
        u = lambda rel, size: 1.0 + rel * rng.uniform(-1, 1, size)  # noqa: E731
        self.ea_n = plant.cable.ea_n * u(errors.ea_rel, n)
        self.linear_mass_kg_per_m = plant.cable.linear_mass_kg_per_m * u(errors.linear_mass_rel, n)
        self.drum_radius_m = plant.winch.drum_radius_m * u(errors.drum_radius_rel, n)
        self.homing_offset_m = errors.homing_max_m * rng.uniform(-1, 1, n)
        hoses = np.array([h.force_n for h in plant.receiver.hoses], dtype=float).reshape(-1, 3)
        self.hose_forces_W = hoses * u(errors.hose_rel, hoses.shape)
        cams = [c.T_C_W for c in plant.cameras]
        self.camera_T_C_W_calibrated = np.array(cams).reshape(-1, 4, 4)
        true = []
        for T in cams:
            T_true = np.array(T, dtype=float)  # rotate the camera about the world origin (left perturbation) ...
            T_true[:3, :3] = R_from_rvec(rng.normal(0, errors.camera_rotation_sigma_rad, 3)) @ T[:3, :3]
            c = -T[:3, :3].T @ T[:3, 3] + rng.normal(0, errors.camera_position_sigma_m, 3)
            T_true[:3, 3] = -T_true[:3, :3] @ c  # ... and put its centre where it really is
            true.append(T_true)
        self.camera_T_C_W = np.array(true).reshape(-1, 4, 4)
        if kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {tuple(KINEMATICS)}, got {kinematics!r}")
        if towers not in ("rigid", "compliant"):
            raise ValueError(f"towers must be 'rigid' or 'compliant', got {towers!r}")
        if not (np.isfinite(tower_stiffness_rel) and 0 <= tower_stiffness_rel < 1):
            raise ValueError(f"tower_stiffness_rel must be in [0, 1), got {tower_stiffness_rel}")
        self.kinematics, self.towers = kinematics, towers
        # drawn last and only when used: the other errors of a seed stay what they were
        self.tower_stiffness = (u(tower_stiffness_rel, len(plant.towers)) if towers == "compliant"
                                else np.ones(len(plant.towers)))
        self.true_plant = self._true_plant_description()
        self.model = CableRobotModel(self.true_plant, kinematics=kinematics, ea_n=self.ea_n,
                                     linear_mass_kg_per_m=self.linear_mass_kg_per_m, towers=towers)
        # The winches were homed at the stow pose: there the commanded and true lengths agree up to
        # the homing offset; away from it the drum radius error accumulates.
        self.home_lengths_m = home_lengths(plant, kinematics, towers=towers)

    def _true_plant_description(self):
        """A Plant with the true exit points and hoses (the per-cable EA and linear mass are passed to
        the catenary model as arrays: the plant file has one rope type)."""
        from cabletrack.plant import plant_from_dict

        d = self.plant.model_dump()
        for c, e in zip(d["cables"], self.exit_points_m):
            c["exit_m"] = tuple(float(x) for x in e)
        for h, f in zip(d["receiver"]["hoses"], self.hose_forces_W):
            h["force_n"] = tuple(float(x) for x in f)
        for t, k in zip(d["towers"], self.tower_stiffness):
            if t["structure"] is not None and k != 1.0:
                t["structure"] = {key: v * k for key, v in t["structure"].items()}
        d["name"] = self.plant.name + " (true)"
        return plant_from_dict(d)

    def true_lengths(self, commanded_m, cable_temperature_c) -> np.ndarray:
        """Unstretched lengths (n,) [m] of the true cables for the nominal controller's commanded ones
        (drum angle = commanded length / nominal radius), at a cable temperature [degC]."""
        nominal_r = self.plant.winch.drum_radius_m
        paid = self.home_lengths_m + (np.asarray(commanded_m) - self.home_lengths_m) * self.drum_radius_m / nominal_r
        dT = cable_temperature_c - self.plant.site.temperature_c
        return (paid + self.homing_offset_m) * (1.0 + self.plant.cable.thermal_expansion_per_k * dT)

    def settle(self, commanded_m, cable_temperature_c, wind_W, T_prior, T_fallback=None):
        """Where the receiver goes: FK of the true plant for commanded lengths under the true loads.

        The wind force depends on the pose (its axis); one fixed-point pass on it is enough (the pose
        moves by millimetres). When Newton fails from T_prior it is retried from T_fallback (4, 4)
        (the commanded pose) with more iterations. Returns the FKResult, its FKInfo and the wind force
        (3,) [N].
        """
        L = self.true_lengths(commanded_m, cable_temperature_c)
        res, info, f = self._settle(L, wind_W, T_prior, 30)
        if not info.balanced and T_fallback is not None:
            res2, info2, f2 = self._settle(L, wind_W, T_fallback, 100)
            if info2.converged or info2.residual_force_n < info.residual_force_n:
                res, info, f = res2, info2, f2
        return res, info, f

    def _settle(self, L, wind_W, T_prior, iterations):
        f = wind_force(self.plant, np.asarray(T_prior)[..., :3, 2], wind_W)
        res, _ = self.model.fk(L, f, T_prior, max_iterations=iterations)
        f = wind_force(self.plant, np.asarray(res.T_W_R)[..., :3, 2], wind_W)
        res, info = self.model.fk(L, f, res.T_W_R, max_iterations=iterations)
        return res, info, f

    def summary(self) -> dict:
        """The drawn errors, for the report and summary.json."""
        return {
            "errors": asdict(self.errors),
            "exit_offsets_mm": np.round(self.exit_offsets_m * 1e3, 2).tolist(),
            "ea_rel": np.round(self.ea_n / self.plant.cable.ea_n - 1, 4).tolist(),
            "linear_mass_rel": np.round(self.linear_mass_kg_per_m / self.plant.cable.linear_mass_kg_per_m - 1, 4).tolist(),
            "drum_radius_rel": np.round(self.drum_radius_m / self.plant.winch.drum_radius_m - 1, 5).tolist(),
            "homing_offset_mm": np.round(self.homing_offset_m * 1e3, 2).tolist(),
            "hose_forces_n": np.round(self.hose_forces_W, 1).tolist(),
            **({"towers": "compliant", "tower_stiffness_rel": np.round(self.tower_stiffness - 1, 4).tolist()}
               if self.towers == "compliant" else {}),
        }


@dataclass
class SeededTwin:
    """What a seeded twin run is made of, drawn in one fixed order so that every loop that runs the twin
    (``sim.runner.run_day``, the live tracker's twin backends) sees the same plant, wind and noise for
    the same seed: the true plant, the wind (n, 3) [m/s] and cable temperature (n,) [degC] on the
    time grid, and the generators left for the pose sensor and the rest."""

    true: "TruePlant"
    wind_W: np.ndarray
    temperature_c: np.ndarray
    rng_sensor: np.random.Generator
    rng_misc: np.random.Generator


def twin_world(plant, times, seed: int, *, errors: TwinErrors, wind: WindSpec, kinematics: str,
               towers: str = "rigid") -> SeededTwin:
    """The seeded twin over ``times`` (a DatetimeIndex in UTC, the control-period grid); towers: the
    true plant's ('rigid' or 'compliant', TruePlant)."""
    ss = np.random.SeedSequence(seed)
    rng_twin, rng_wind, rng_sensor, rng_misc = (np.random.default_rng(s) for s in ss.spawn(4))
    true = TruePlant(plant, errors, rng_twin, kinematics=kinematics, towers=towers)
    t_s = (times - times[0]).total_seconds().to_numpy()
    return SeededTwin(true, wind_series(wind, t_s, rng_wind), cable_temperature_c(plant, times, errors),
                     rng_sensor, rng_misc)


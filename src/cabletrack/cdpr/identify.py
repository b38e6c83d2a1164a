"""Self-calibration of the cable robot: its parameters from measured poses, winch lengths and tensions.

Each sample is one instant of the plant at rest (quasi-static): the receiver's pose as the cameras
measured it (``T_W_R`` with its 6x6 covariance over (rotation vector, translation), left
perturbations in W, docs/conventions.md), the rope each winch has paid out according to its drum
(``lengths_m``, the commanded unstretched lengths: drum angle times the nominal radius, measured from
``exit_m``), the load cells' tensions at the attachments (``tensions_n``) and the cables' temperature.

Parameters (per cable ``c``; per tower ``k`` where the plant's towers have a ``structure``):

- ``exit_c`` (3) [m]: the exit point's offset from the plant file's ``exit_m``;
- ``ea_c`` [1]: the rope's EA over the plant's, minus 1;
- ``mass_c`` [1]: the rope's linear mass over the plant's, minus 1 (it sets the sag);
- ``offset_c`` [m]: the unstretched length's offset (homing), added to what the drum paid out;
- ``drum_c`` [1]: the drum's radius over the nominal one, minus 1, applied to the rope paid out since
  homing at ``home_lengths_m`` (the stow pose);
- ``tower_k`` [1]: the tower's stiffness (E I, E A, guys together) over the plant file's, minus 1;
- with ``pose_errors`` (:class:`PoseErrors`), the parameters ``beta`` of a linear model of the
  measured poses' errors, estimated with the robot's under their own prior: sample ``i``'s pose
  errs (measured minus true; rotation vector about its centre, translation, left perturbation in W)
  by ``S_i beta``, so the true attachment points are ``t_i - v_i + exp(-w_i) (B_i - t_i)`` with
  ``(w_i, v_i) = S_i beta``, ``B_i`` the measured ones and ``t_i`` the measured centre. The model is
  the camera network's calibration errors (``PoseErrors.cameras``, built by
  ``pose.camera_pose_errors``): six per camera, through the pose solve's sensitivity at each pose.
  The bias they cause is not one for the day: it changes with the pose and with which cameras see
  it (on the twin up to 6 mrad and 3 mm), and a fit that takes the poses as unbiased turns it into
  exit, offset and drum errors of centimetres with sigmas that leave it out. Errors the robot data
  cannot tell from its exits (a common motion of all cameras is one of the world, and of all the
  exits) stay where their prior holds them, and the exits' sigmas then include them.

The true unstretched length is then ``(L_home + (L - L_home)(1 + drum_c) + offset_c)(1 + alpha dT)``
(alpha the rope's thermal expansion, dT the cable temperature above the plant's reference); the model's
is cdpr's: the cable with its EA and weight from the swivelling pulley at ``exit_m + exit_c`` plus
the tower's deflection to the attachment, holding the measured tension at the attachment (catenary:
``catenary_from_tension_b`` with the pulley's tangent fixed point, as the IK; straight: L0 = (chord +
wrap) / (1 + T / EA)). The residual is their difference, weighted by its standard deviation, in which
the pose's covariance and the tension's noise are propagated through the cable's length derivatives:

    sigma_L^2 = g^T Sigma_pose g + (dL/dT sigma_T)^2 + sigma_model^2

with ``g = -(b x u, u)`` (``u`` the cable's unit tangent at the attachment toward the exit, ``b``
the arm from the receiver's centre) and ``sigma_T = sqrt((rel T)^2 + abs^2)`` (the twin's load
cells: 1 % and 20 N). The measured tensions are inputs, not predictions: with 8 cables and 6 DOF the
tensions are not a function of the pose (a 2-D null space that the lengths, not the statics, fix),
so a model's statics cannot predict them without the very lengths being identified.

Each cable's residuals depend only on its own parameters and its tower's (the pose is measured), so
the Jacobian is block-sparse per tower: central differences of whole groups of columns whose
cables do not overlap (15 groups, 30 evaluations at mosaic-30m) give it dense to
``scipy.optimize.least_squares`` (trust region, exact solver). A Gaussian prior around the nominal plant
(``Prior``: the sizes of the build tolerances) keeps the combinations the data cannot see where they
were; ``identifiability`` names them: the right singular vectors of the data's whitened Jacobian
(columns in prior sigmas) whose singular value is below 1, i.e. where the data say less than the
prior. Pose errors are correlated across the cables of one sample; the weights treat them as
independent (the per-cable blocks are right, the cross-cable covariances are not).

References
----------
[1] A. Pott, "Cable-Driven Parallel Robots: Theory and Application", Springer STAR 120, 2018,
    sec. 6 (calibration: kinematic parameters from redundant length measurements).
[2] J. Nocedal, S. J. Wright, "Numerical Optimization", 2nd ed., Springer, 2006, ch. 10 (nonlinear
    least squares; the covariance (J^T W J)^-1 of the Gauss-Newton solution).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from cabletrack.exchange.identification_samples import Samples  # the samples file's data

from .catenary import catenary_from_tension_b
from .geometry import EZ, attachment_points_world, chord_tangent, robot_from_plant, spans, straight_tangent
from .model import null_space_turn
from .supports import exit_displacements, exit_flexibility, tower_forces

__all__ = ["Samples", "Prior", "Identification", "identify", "predict_lengths", "parameter_names", "information_gain",
           "identified_plant", "identified_model", "design_calibration", "excitation_samples", "PoseErrors",
           "camera_parameter_names",
           "CalibrationDesign",
           "TensionNoise"]

CABLE_PARAMS = ("exit_x", "exit_y", "exit_z", "ea", "mass", "offset", "drum")
CABLE_UNITS = ("m", "m", "m", "1", "1", "m", "1")


@dataclass(frozen=True)
class TensionNoise:
    """Load cell noise: sigma_T = sqrt((relative T)^2 + absolute_n^2) [N] (the twin's: 1 %, 20 N)."""

    relative: float = 0.01
    absolute_n: float = 20.0


@dataclass(frozen=True)
class Prior:
    """Standard deviations of the prior around the nominal plant (the build tolerances; the twin's
    default errors are inside them): exit points per axis [m], EA and linear mass [1], length
    offset [m], drum radius [1], tower stiffness [1]."""

    exit_m: float = 0.05
    ea: float = 0.2
    mass: float = 0.1
    offset_m: float = 0.01
    drum: float = 0.005
    tower: float = 0.3

    def sigmas(self, m: int, k: int) -> np.ndarray:
        per = [self.exit_m] * 3 + [self.ea, self.mass, self.offset_m, self.drum]
        return np.array(per * m + [self.tower] * k, float)


def camera_parameter_names(camera_names) -> list:
    """The six parameters of each camera's calibration error, in order: ``cam_rx[name]`` .. ``cam_rz``,
    ``cam_x[name]`` .. ``cam_z`` (:meth:`PoseErrors.cameras`)."""
    return [f"cam_{a}[{c}]" for c in camera_names for a in ("rx", "ry", "rz", "x", "y", "z")]


@dataclass(frozen=True)
class PoseErrors:
    """A linear model of the measured poses' errors (module docstring): sample i errs by
    ``sensitivity[i] @ beta`` (rotation vector about its centre [rad], translation [m]; measured minus
    true), beta (q,) ~ N(0, diag(sigma^2)). kind: what the parameters are ('cameras'); names (q,), units (q,),
    sigma (q,) the prior's standard deviations, sensitivity (n, 6, q)."""

    kind: str
    names: list
    units: list
    sigma: np.ndarray
    sensitivity: np.ndarray

    def __post_init__(self):
        q = len(self.names)
        S = np.asarray(self.sensitivity, float)
        if S.ndim != 3 or S.shape[1:] != (6, q) or len(self.sigma) != q or len(self.units) != q:
            raise ValueError(f"PoseErrors: sensitivity must be (n, 6, {q}) with {q} sigmas and units, got "
                             f"{S.shape}, {len(self.sigma)}, {len(self.units)}")
        if not np.all(np.isfinite(S)):
            bad = int(np.sum(~np.all(np.isfinite(S.reshape(len(S), -1)), axis=1)))
            raise ValueError(f"PoseErrors: the sensitivity of {bad} of {len(S)} poses is not finite "
                             "(fewer than 3 LEDs seen there): leave those samples out")
        object.__setattr__(self, "sensitivity", S)
        object.__setattr__(self, "sigma", np.asarray(self.sigma, float))

    @classmethod
    def cameras(cls, camera_names, sensitivity, *, rotation_rad: float = 1e-4,
                position_m: float = 3e-3) -> "PoseErrors":
        """The camera network's calibration errors, six per camera (``cam_rx[name]`` .. ``cam_rz``: a turn
        about its centre in C [rad]; ``cam_x[name]`` .. ``cam_z``: its centre's move in W [m]), with the
        pose solve's sensitivity (n, 6, 6 c) (``pose.camera_sensitivity``)."""
        units, sig = [], []
        for _ in camera_names:
            units += ["rad"] * 3 + ["m"] * 3
            sig += [rotation_rad] * 3 + [position_m] * 3
        return cls("cameras", camera_parameter_names(camera_names), units, np.array(sig), sensitivity)

    def subset(self, idx) -> "PoseErrors":
        """The model on the samples idx."""
        return PoseErrors(self.kind, self.names, self.units, self.sigma, self.sensitivity[idx])


@dataclass
class Identification:
    """The result of :func:`identify`.

    names (p,): parameter names (``exit_x[nw-upper]``, ..., ``tower[ne]``, then the pose errors'
    ``cam_rx[cam-n]`` ...); units (p,);
    estimate (p,): the deviations from nominal (see the module docstring); covariance (p, p), scaled
    by max(1, chi2 / dof); sigma (p,); prior_sigma (p,); singular_values (p,) of the data's
    whitened Jacobian with columns in prior sigmas (below 1: the data say less than the prior);
    weak: combinations the data cannot tell (list of dicts: singular value and the parameters
    with their weights); info: cost, chi2_per_dof, iterations, status, message, n_residuals,
    rms_mm (unweighted length residuals), kinematics, towers.
    """

    names: list
    units: list
    estimate: np.ndarray
    covariance: np.ndarray
    sigma: np.ndarray
    prior_sigma: np.ndarray
    singular_values: np.ndarray
    weak: list
    info: dict = field(default_factory=dict)

    def value(self, name: str) -> float:
        return float(self.estimate[self.names.index(name)])

    def to_record(self) -> dict:
        """A JSON-able record that restores the identified model (the live service's telemetry keeps
        the model in use, ``runtime.telemetry``'s ``models``): names, units, estimate, sigma,
        prior_sigma, info. The covariance and the weak combinations are left out (the covariance of
        108 parameters is about 250 kB of text, which a cycle's transaction need not carry; a model
        needs the estimate)."""
        return {"names": list(self.names), "units": list(self.units), "estimate": self.estimate.tolist(),
                "sigma": self.sigma.tolist(), "prior_sigma": self.prior_sigma.tolist(), "info": self.info}

    @classmethod
    def from_record(cls, d: dict) -> "Identification":
        """The inverse of :meth:`to_record` (covariance: the diagonal sigma**2); a record that does not
        hold equal-length finite arrays raises ValueError saying what is wrong."""
        try:
            names, units = list(d["names"]), list(d["units"])
            x, sig, prior = (np.asarray(d[k], float) for k in ("estimate", "sigma", "prior_sigma"))
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"not an identification record ({err!r}): expected names, units, estimate, sigma, "
                             "prior_sigma") from None
        if not (len(names) == len(units) == x.shape[0] == sig.shape[0] == prior.shape[0]) or x.ndim != 1:
            raise ValueError(f"an identification record of {len(names)} names, {len(units)} units and "
                             f"{x.shape}, {sig.shape}, {prior.shape} values: expected one of each per parameter")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(sig)) and np.all(np.isfinite(prior))):
            raise ValueError("an identification record with values that are not finite")
        return cls(names, units, x, np.diag(sig ** 2), sig, prior, np.zeros(0), [], dict(d.get("info") or {}))

    def indices(self, prefix: str) -> np.ndarray:
        """Indices of the parameters whose names start with prefix ('tower[', 'cam_')."""
        return np.array([i for i, nm in enumerate(self.names) if nm.startswith(prefix)], int)

    def cable_parameters(self, m: int) -> dict:
        """The estimate as arrays: exit_offsets_m (m, 3), ea_scale (m,), mass_scale (m,),
        length_offset_m (m,), drum_scale (m,), tower_stiffness_scale (k,), pose_errors (q,) (the pose
        error model's parameters, empty without one)."""
        x = self.estimate[:7 * m].reshape(m, 7)
        k = len(self.indices("tower["))
        return {"exit_offsets_m": x[:, :3], "ea_scale": 1 + x[:, 3], "mass_scale": 1 + x[:, 4],
                "length_offset_m": x[:, 5], "drum_scale": 1 + x[:, 6],
                "tower_stiffness_scale": 1 + self.estimate[self.indices("tower[")],
                "pose_errors": self.estimate[7 * m + k:]}


def _compliant_towers(plant):
    """Indices of the towers with a structure and, per cable, its compliant tower's index (-1: rigid)."""
    towers = [t.name for t in plant.towers if t.structure is not None]
    of_cable = np.array([towers.index(c.tower) if c.tower in towers else -1 for c in plant.cables])
    return towers, of_cable



def parameter_names(plant, towers: str = "rigid", pose_errors: PoseErrors | None = None) -> tuple[list, list]:
    """Names and units of the parameter vector for a plant ('rigid' towers: no tower parameters;
    pose_errors: its parameters at the end)."""
    names, units = [], []
    for c in plant.cables:
        names += [f"{p}[{c.name}]" for p in CABLE_PARAMS]
        units += list(CABLE_UNITS)
    if towers == "compliant":
        for t in _compliant_towers(plant)[0]:
            names.append(f"tower[{t}]")
            units.append("1")
    if pose_errors is not None:
        names += list(pose_errors.names)
        units += list(pose_errors.units)
    return names, units


class _Problem:
    """The residuals of one identification: the plant, the samples and the noise model."""

    def __init__(self, plant, samples: Samples, kinematics, towers, tension_noise, model_sigma_m,
                 tower_passes, pose_errors: PoseErrors | None = None):
        if kinematics not in ("catenary", "straight"):
            raise ValueError(f"kinematics must be 'catenary' or 'straight', got {kinematics!r}")
        if towers not in ("rigid", "compliant"):
            raise ValueError(f"towers must be 'rigid' or 'compliant', got {towers!r}")
        self.plant, self.s, self.kinematics, self.towers = plant, samples, kinematics, towers
        self.robot = robot_from_plant(plant)
        self.m = self.robot.n_cables
        if samples.lengths_m.shape[1] != self.m:
            raise ValueError(f"samples have {samples.lengths_m.shape[1]} cables, plant {plant.name!r} {self.m}")
        self.tower_names, self.tower_of = _compliant_towers(plant)
        self.C = exit_flexibility(plant) if towers == "compliant" else None
        if towers == "compliant" and self.C is None:
            raise ValueError(f"plant {plant.name!r} has no tower structures: towers='compliant' needs them")
        self.k = len(self.tower_names) if self.C is not None else 0
        self.passes = tower_passes
        self.B = attachment_points_world(self.robot, samples.T_W_R)  # (n, m, 3)
        dT = (np.zeros(samples.n) if samples.temperature_c is None  # unknown (NaN): the reference's
              else np.nan_to_num(samples.temperature_c - plant.site.temperature_c, nan=0.0))
        self.thermal = 1.0 + plant.cable.thermal_expansion_per_k * dT  # (n,)
        if pose_errors is not None and len(pose_errors.sensitivity) != samples.n:
            raise ValueError(f"the pose error model has {len(pose_errors.sensitivity)} poses, the samples {samples.n}")
        self.E = pose_errors
        self.q = 0 if pose_errors is None else len(pose_errors.names)
        self.p_robot = 7 * self.m + self.k
        self.p = self.p_robot + self.q
        self.sigma_L = self._length_sigma(tension_noise, model_sigma_m)

    def prior_sigmas(self, prior: "Prior") -> np.ndarray:
        sig = prior.sigmas(self.m, self.k)
        return sig if self.E is None else np.concatenate([sig, self.E.sigma])

    def unpack(self, theta):
        x = theta[:7 * self.m].reshape(self.m, 7)
        tw = 1.0 + theta[7 * self.m:7 * self.m + self.k]
        return x[:, :3], 1 + x[:, 3], 1 + x[:, 4], x[:, 5], x[:, 6], tw

    def corrected_B(self, theta):
        """The attachment points (n, m, 3) [m] with the pose errors of theta removed (module docstring)."""
        if self.E is None:
            return self.B
        from cabletrack.geometry import R_from_rvec

        d = self.E.sensitivity @ theta[self.p_robot:]  # (n, 6): each pose's error
        t = self.s.T_W_R[:, None, :3, 3]
        R = R_from_rvec(-d[:, :3])  # (n, 3, 3)
        return t - d[:, None, 3:] + np.einsum("nij,nmj->nmi", R, self.B - t)

    def model_lengths(self, theta, tensions=None, B=None):
        """The model's unstretched lengths (n, m) [m] at the measured poses and tensions."""
        d_exit, ea_s, mass_s, _, _, tw = self.unpack(theta)
        T = self.s.tensions_n if tensions is None else tensions
        B = self.corrected_B(theta) if B is None else B
        r0 = self.robot
        ea = np.asarray(r0.ea_n, float) * ea_s
        wl = np.asarray(r0.weight_per_length_n_m, float) * mass_s
        exits = r0.exits_m + d_exit
        u = np.zeros(B.shape)
        C = None
        if self.C is not None:
            scale = np.ones(self.m)
            has = self.tower_of >= 0
            scale[has] = 1.0 / tw[self.tower_of[has]]
            C = np.repeat(scale, 3)[:, None] * self.C
        for _ in range(self.passes if C is not None else 1):
            robot = r0.with_(exits_m=exits + u, ea_n=ea, weight_per_length_n_m=wl)
            L, t_exit, tan_exit = _cable_lengths(robot, B, T, self.kinematics)
            if C is None:
                break
            u = exit_displacements(C, tower_forces(t_exit, tan_exit))
        return L

    def paid_lengths(self, theta):
        """The true unstretched lengths (n, m) [m] that the drums paid out, by the parameters."""
        _, _, _, offset, drum, _ = self.unpack(theta)
        h = self.s.home_lengths_m
        return (h + (self.s.lengths_m - h) * (1 + drum) + offset) * self.thermal[:, None]

    def _length_sigma(self, noise: TensionNoise, model_sigma_m):
        """sigma_L (n, m) [m] at nominal: the pose covariance and the tension noise propagated."""
        th0 = np.zeros(self.p)
        T = self.s.tensions_n
        sT = np.hypot(noise.relative * T, noise.absolute_n)
        dT = 1e-3 * T
        dLdT = (self.model_lengths(th0, T + dT) - self.model_lengths(th0, T - dT)) / (2 * dT)
        # the pose: g = dL/d(rotation vector, translation); dL/dB by central differences per axis
        g = np.zeros(self.B.shape[:2] + (6,))
        h = 1e-4
        arm = self.B - self.s.T_W_R[:, None, :3, 3]
        for a in range(3):
            e = np.zeros(3)
            e[a] = h
            dB = (self.model_lengths(th0, B=self.B + e) - self.model_lengths(th0, B=self.B - e)) / (2 * h)
            g[..., 3 + a] = dB
        # rotation dtheta moves B by dtheta x b: dL = dL/dB . (dtheta x b) = (b x dL/dB) . dtheta
        g[..., :3] = np.cross(arm, g[..., 3:])
        self.g = g  # dL/d(a move of the attachment: a turn about the centre, a translation) (n, m, 6)
        if self.s.pose_covariance is not None:
            var_pose = np.einsum("nmi,nij,nmj->nm", g, self.s.pose_covariance, g)
        else:
            sr, sp = self.s.pose_sigma
            var_pose = sr ** 2 * np.sum(g[..., :3] ** 2, -1) + sp ** 2 * np.sum(g[..., 3:] ** 2, -1)
        return np.sqrt(var_pose + (dLdT * sT) ** 2 + model_sigma_m ** 2)

    def residuals(self, theta):
        return ((self.model_lengths(theta) - self.paid_lengths(theta)) / self.sigma_L).ravel()

    def pattern(self):
        """(m, p) bool: a cable's residuals see its own and its tower's cables' parameters."""
        m = self.m
        P = np.zeros((m, self.p_robot), bool)
        for c in range(m):
            mates = [c] if self.C is None or self.tower_of[c] < 0 else list(np.flatnonzero(self.tower_of == self.tower_of[c]))
            for j in mates:
                P[c, 7 * j:7 * j + 7] = True
            if self.C is not None and self.tower_of[c] >= 0:
                P[c, 7 * m + self.tower_of[c]] = True
        return P

    def jacobian(self, theta, step):
        """d(residuals)/d(theta) (n m, p), dense: the robot's columns by central differences (steps (p,))
        of groups of columns whose cables do not overlap (greedy colouring of the pattern: 15 groups at
        mosaic-30m); the pose errors' analytically, ``-g_i S_i / sigma`` (a pose error moves the
        attachments, and g is a length's derivative by their move, at nominal)."""
        P = self.pattern()
        groups, rows_of = [], []
        for j in range(self.p_robot):
            for g, rows in zip(groups, rows_of):
                if not np.any(rows & P[:, j]):
                    g.append(j)
                    rows |= P[:, j]
                    break
            else:
                groups.append([j])
                rows_of.append(P[:, j].copy())
        n, m = self.s.n, self.m
        J = np.zeros((n, m, self.p))
        for g in groups:
            d = np.zeros(self.p)
            d[g] = step[g]
            diff = (self.residuals(theta + d) - self.residuals(theta - d)).reshape(n, m)
            for j in g:
                J[:, P[:, j], j] = diff[:, P[:, j]] / (2 * step[j])
        if self.E is not None:
            J[..., self.p_robot:] = -np.einsum("nmi,niq->nmq", self.g, self.E.sensitivity) / self.sigma_L[..., None]
        return J.reshape(n * m, self.p)


def _cable_lengths(robot, B, T_att, kinematics, iterations: int = 30, tol_m: float = 1e-12):
    """Unstretched lengths (n, m) from exit_m for cables holding tensions T_att (n, m) [N] at B (n, m, 3);
    with the exit tensions and exit tangents (n, m, 3) for the towers' loads."""
    r = robot.pulley_radius_m
    ea = np.broadcast_to(np.asarray(robot.ea_n, float), T_att.shape)
    if kinematics == "straight":
        tan = straight_tangent(robot, B)
        dx, dz, p, beta, e_h = spans(robot, B, tan)
        free = np.hypot(dx, dz) / (1 + T_att / ea)
        t_exit, tan_a = T_att, tan
    else:
        wl = np.broadcast_to(np.asarray(robot.weight_per_length_n_m, float), T_att.shape)
        tan = chord_tangent(robot, B)
        init = None
        for _ in range(iterations):  # the pulley's exit follows the catenary's tangent (the IK's fixed point)
            dx, dz, p, beta, e_h = spans(robot, B, tan)
            cat = catenary_from_tension_b(dx, dz, T_att, ea, wl, initial=init)
            init = (cat.horizontal_force, cat.vertical_force_a, cat.unstretched_length)
            new = cat.tangent_a
            step = np.max(np.abs(new - tan) * r[..., None]) if new.size else 0.0
            tan = new
            if step <= tol_m:
                break
        dx, dz, p, beta, e_h = spans(robot, B, tan)
        cat = catenary_from_tension_b(dx, dz, T_att, ea, wl, initial=init)
        free, t_exit, tan_a = cat.unstretched_length, cat.tension_a, cat.tangent_a
    L = free + r * beta / (1 + t_exit / ea)
    tan3 = tan_a[..., 0:1] * e_h + tan_a[..., 1:2] * EZ
    return L, t_exit, tan3


def predict_lengths(plant, theta, samples: Samples, *, kinematics="catenary", towers="rigid",
                    tower_passes: int = 4, pose_errors: PoseErrors | None = None):
    """(model lengths, paid-out lengths) (n, m) [m] of parameters theta (p,) on samples: their difference is
    the identification's residual (for tests and for a look at the fit); with pose_errors (the model
    at these samples) theta ends with its parameters, and the poses are corrected by them."""
    pr = _Problem(plant, samples, kinematics, towers, TensionNoise(), 0.0, tower_passes, pose_errors=pose_errors)
    return pr.model_lengths(np.asarray(theta, float)), pr.paid_lengths(np.asarray(theta, float))


def identify(plant, samples: Samples, *, kinematics: str = "catenary", towers: str = "rigid",
             prior: Prior | None = Prior(), tension_noise: TensionNoise = TensionNoise(),
             model_sigma_m: float = 2e-4, tower_passes: int = 4, max_nfev: int = 30,
             pose_errors: PoseErrors | None = None) -> Identification:
    """Weighted nonlinear least squares of the robot's parameters on samples (see the module docstring).

    plant: the nominal Plant; samples: :class:`Samples`; kinematics: 'catenary' or 'straight' (as the
    plant's true cables: the twin's default is the catenary); towers: 'rigid' or 'compliant' (adds a
    stiffness per tower with a structure); prior: :class:`Prior` or None (no prior: unidentifiable
    combinations then make the covariance singular, reported as infinite sigmas); tension_noise:
    :class:`TensionNoise`; model_sigma_m [m]: a floor on every residual's sigma (the model's own
    error); tower_passes: fixed-point passes on the towers' deflection; pose_errors: a
    :class:`PoseErrors` model of the measured poses' errors (the cameras' calibration, module
    docstring) whose parameters are estimated with the robot's, under its own prior (kept with
    ``prior=None`` too: no data can tell a common motion of poses and exits apart).
    """
    pr = _Problem(plant, samples, kinematics, towers, tension_noise, model_sigma_m, tower_passes,
                  pose_errors=pose_errors)
    names, units = parameter_names(plant, towers if pr.k else "rigid", pose_errors=pose_errors)
    sig_prior = pr.prior_sigmas(Prior() if prior is None else prior)
    use_prior = prior is not None
    # unknowns in prior sigmas (well scaled); the prior's residuals are then the unknowns themselves
    # (the pose errors' prior stays without the robot's: nothing else holds their common motion)
    held = np.arange(pr.p) if use_prior else np.arange(pr.p_robot, pr.p)
    fun = lambda z: np.concatenate([pr.residuals(z * sig_prior), z[held]])  # noqa: E731
    h = 1e-3 * sig_prior  # central differences at a thousandth of the prior's sigma
    jac_data = lambda z: pr.jacobian(z * sig_prior, h) * sig_prior  # noqa: E731
    jac = lambda z: np.vstack([jac_data(z), np.eye(pr.p)[held]])  # noqa: E731
    sol = scipy.optimize.least_squares(fun, np.zeros(pr.p), jac=jac, method="trf", tr_solver="exact",
                                       x_scale=1.0, max_nfev=max_nfev, xtol=1e-14, ftol=1e-14, gtol=1e-12)
    J = jac(sol.x)
    nres = pr.s.n * pr.m
    Jd = J[:nres]
    r_data = sol.fun[:nres]
    dof = max(nres - pr.p, 1)
    chi2 = float(r_data @ r_data) / dof
    scale = max(1.0, chi2)  # honest: a fit worse than its noise model widens the sigmas, never narrows
    JtJ = J.T @ J
    try:
        cov_z = np.linalg.inv(JtJ) if len(held) == pr.p else np.linalg.pinv(JtJ)
    except np.linalg.LinAlgError:
        cov_z = np.linalg.pinv(JtJ)
    cov = scale * cov_z * np.outer(sig_prior, sig_prior)
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    U, sv, Vt = np.linalg.svd(Jd / np.sqrt(scale), full_matrices=False)
    null = sv < 1e-9 * sv.max()
    if not use_prior and np.any(null):
        # without a prior, a combination the data do not see at all has no finite sigma
        sigma = np.where(np.abs(Vt[null]).max(axis=0) > 1e-3, np.inf, sigma)
    weak = []
    for s_, v in zip(sv, Vt):
        if s_ >= 1.0:
            continue
        order = np.argsort(-np.abs(v))
        keep = [int(i) for i in order if abs(v[i]) >= 0.2][:6]
        weak.append({"singular_value": float(s_),
                     "parameters": {names[i]: round(float(v[i]), 3) for i in keep}})
    L_model = pr.model_lengths(sol.x * sig_prior)
    L_paid = pr.paid_lengths(sol.x * sig_prior)
    info = {"cost": float(sol.cost), "chi2_per_dof": chi2, "iterations": int(sol.nfev), "status": int(sol.status),
            "message": str(sol.message), "n_samples": int(pr.s.n), "n_residuals": int(nres),
            "rms_mm": float(1e3 * np.sqrt(np.mean((L_model - L_paid) ** 2))),
            "kinematics": kinematics, "towers": towers, "prior": prior.__dict__ if use_prior else None,
            "tension_noise": tension_noise.__dict__, "model_sigma_m": model_sigma_m,
            "pose_errors": None if pose_errors is None else pose_errors.kind}
    return Identification(names, units, sol.x * sig_prior, cov, sigma, sig_prior, sv, weak, info)


def identified_plant(plant, ident: Identification):
    """The plant file with the identified exits and tower stiffnesses (the ropes' EA and mass, the
    length offsets and drum radii are per cable: :func:`identified_model` carries them)."""
    from cabletrack.plant import plant_from_dict

    m = len(plant.cables)
    x = ident.cable_parameters(m)
    d = plant.model_dump()
    for c, e in zip(d["cables"], plant.exit_points_m + x["exit_offsets_m"]):
        c["exit_m"] = tuple(float(v) for v in e)
    k = iter(x["tower_stiffness_scale"])
    for t in d["towers"]:
        if t["structure"] is not None and len(x["tower_stiffness_scale"]):
            s = float(next(k))
            t["structure"] = {key: v * s for key, v in t["structure"].items()}
    d["name"] = plant.name + " (identified)"
    return plant_from_dict(d)


def identified_model(plant, ident: Identification, *, kinematics: str = "catenary", towers: str = "rigid",
                     home_lengths_m=None, tension_margin_n: float | None = None):
    """A controller's model (cdpr.RobotModel) of the identified robot: the IK's lengths are the drum
    commands that pay the identified unstretched lengths out through the identified drums and length
    offsets (homed at home_lengths_m (m,) [m]; the cables' temperature is not known to the controller
    and is left out); tension_margin_n: as control.nominal_model's (default tension_min)."""
    from .model import CableRobotModel

    m = len(plant.cables)
    x = ident.cable_parameters(m)
    margin = plant.cable.tension_min_n if tension_margin_n is None else tension_margin_n
    return _IdentifiedModel(identified_plant(plant, ident), kinematics=kinematics, ea_n=plant.cable.ea_n * x["ea_scale"],
                            linear_mass_kg_per_m=plant.cable.linear_mass_kg_per_m * x["mass_scale"],
                            tension_margin_n=margin, towers=towers, _base=CableRobotModel,
                            _drum=(np.asarray(home_lengths_m, float), x["drum_scale"], x["length_offset_m"]))


class _IdentifiedModel:
    """CableRobotModel whose lengths are drum commands: cmd = h + (L0 - offset - h) / drum_scale."""

    def __init__(self, plant, *, _base, _drum, **kw):
        self._m = _base(plant, **kw)
        self.plant, self.n, self.tension_margin_n = self._m.plant, self._m.n, self._m.tension_margin_n
        self._h, self._s, self._o = _drum

    def _cmd(self, L):
        return self._h + (np.asarray(L, float) - self._o - self._h) / self._s

    def _true(self, cmd):
        return self._h + (np.asarray(cmd, float) - self._h) * self._s + self._o

    def ik(self, T_W_R, force_W, *, tension_change_n=None):
        import dataclasses

        r = self._m.ik(T_W_R, force_W, tension_change_n=tension_change_n)
        return dataclasses.replace(r, unstretched_lengths=self._cmd(r.unstretched_lengths))

    def null_space(self, T_W_R):
        return self._m.null_space(T_W_R)

    def fk(self, lengths_m, force_W, T_prior, *, max_iterations: int = 30):
        return self._m.fk(self._true(lengths_m), force_W, T_prior, max_iterations=max_iterations)

    def wrench_matrix(self, T_W_R):
        return self._m.wrench_matrix(T_W_R)

    def compliance(self, T_W_R, lengths_m):
        return self._m.compliance(T_W_R, self._true(lengths_m)) / self._s


def information_gain(plant, result: Identification, candidates: Samples, *, kinematics: str = "catenary",
                     towers: str = "rigid", tension_noise: TensionNoise = TensionNoise(),
                     model_sigma_m: float = 2e-4, tower_passes: int = 4,
                     pose_errors: PoseErrors | None = None) -> np.ndarray:
    """Which poses would tell the weak combinations apart: per candidate sample (n,), the information
    it would add to ``result``, ``0.5 log det(I + J_i Sigma J_i^T)`` [nat] (J_i its whitened length
    residuals' Jacobian (m, p), Sigma the result's covariance; the D-optimal criterion of experiment
    design). Candidates are Samples at the poses one could visit, with the tensions one would hold
    there (the nominal IK's, say) and their lengths (unused); the larger, the more the pose teaches.
    pose_errors: the result's pose error model at the candidates' poses (when the result has one)."""
    pr = _Problem(plant, candidates, kinematics, towers, tension_noise, model_sigma_m, tower_passes,
                  pose_errors=pose_errors)
    if pr.p != len(result.estimate):
        raise ValueError(f"candidates give {pr.p} parameters, the result has {len(result.estimate)}")
    J = pr.jacobian(result.estimate, 1e-3 * result.prior_sigma).reshape(candidates.n, pr.m, pr.p)
    M = np.einsum("nip,pq,njq->nij", J, result.covariance, J) + np.eye(pr.m)
    return 0.5 * np.linalg.slogdet(M)[1]


@dataclass
class CalibrationDesign:
    """The result of :func:`design_calibration`: T_W_R (k, 4, 4) the chosen poses in visiting order;
    index (k,) their indices among the candidates; gain_nat (k,) the information each added when it
    was chosen [nat] (greedy, in the order chosen: ``order``); order (k,) the rank of each visited pose
    in the greedy choice; total_nat: the information the sweep adds to the base, 0.5 log det
    (I_with / I_base) [nat]; info: candidates, phases, amplitude_n, kinematics, towers."""

    T_W_R: np.ndarray
    index: np.ndarray
    gain_nat: np.ndarray
    order: np.ndarray
    total_nat: float
    info: dict = field(default_factory=dict)


def excitation_samples(model, T_W_R, *, amplitude_n: float = 2000.0, phases: int = 4,
                       home_lengths_m=None) -> tuple[Samples, np.ndarray]:
    """Samples (lengths, tensions; poses exact) a controller's model would hold at poses T_W_R (k, 4, 4)
    with its tensions turned in the null space (as ``control.TensionExcitation``: the largest cable's
    change amplitude_n [N], at ``phases`` angles around the circle; phases 1 or amplitude 0: the plain
    IK), and the candidate index of each sample. home_lengths_m (m,) [m]: the winches' homing lengths
    (the drum error grows from them; default the model's IK at the plant's stow position). Infeasible
    poses are left out."""
    T_W_R = np.asarray(T_W_R, float).reshape(-1, 4, 4)
    f0 = np.zeros(3)
    Ts, Ls, ts, which = [], [], [], []
    for i, T in enumerate(T_W_R):
        r0 = model.ik(T, f0)
        if not bool(r0.feasible):
            continue
        changes = [None]
        if amplitude_n > 0 and phases > 1:
            N = model.null_space(T)
            changes = []
            for phi in 2 * np.pi * np.arange(phases) / phases:
                v = null_space_turn(N, phi)
                changes.append(None if v is None else amplitude_n * v)
        for ch in changes:
            r = model.ik(T, f0, tension_change_n=ch)
            Ts.append(T)
            Ls.append(np.asarray(r.unstretched_lengths, float))
            ts.append(np.asarray(r.tensions, float))
            which.append(i)
    if not Ts:
        raise ValueError("no candidate pose is feasible")
    if home_lengths_m is None:
        stow = np.eye(4)
        stow[:3, 3] = model.plant.receiver.stow_position_m
        home_lengths_m = model.ik(stow, f0).unstretched_lengths
    return Samples(np.array(Ts), np.array(Ls), np.array(ts), np.asarray(home_lengths_m, float)), np.array(which)


def design_calibration(plant, model, candidates_T_W_R, n_poses: int, *, base: Samples | None = None,
                       amplitude_n: float = 2000.0, phases: int = 4, kinematics: str = "catenary",
                       towers: str = "rigid", prior: Prior = Prior(), tension_noise: TensionNoise = TensionNoise(),
                       model_sigma_m: float = 2e-4, start_T_W_R=None, pose_error_model=None,
                       home_lengths_m=None) -> CalibrationDesign:
    """A calibration sweep chosen by D-optimal design: n_poses of the candidate poses (k, 4, 4) that
    add the most information, ``0.5 log det(I + J_i Sigma J_i^T)`` [nat] (information_gain's
    criterion), to the prior plus the base samples (e.g. the day's aim poses), chosen greedily one
    pose at a time with Sigma updated after each (a pose's rows are its ``phases`` excitation samples,
    :func:`excitation_samples`, as the controller's ``TensionExcitation`` would hold it); then ordered
    for visiting by nearest neighbour from start_T_W_R (default the first chosen). model: the
    controller's model (cdpr.CableRobotModel) that gives the tensions held there; pose_error_model: a
    function of poses (n, 4, 4) giving their :class:`PoseErrors` (``pose.camera_pose_errors`` with the
    plant bound), or None."""
    if n_poses < 1:
        raise ValueError(f"n_poses must be >= 1, got {n_poses}")
    cand, which = excitation_samples(model, candidates_T_W_R, amplitude_n=amplitude_n, phases=phases,
                                     home_lengths_m=home_lengths_m)
    errors_at = (lambda T: None) if pose_error_model is None else pose_error_model  # noqa: E731
    pr = _Problem(plant, cand, kinematics, towers, tension_noise, model_sigma_m, 4, pose_errors=errors_at(cand.T_W_R))
    sig = pr.prior_sigmas(prior)
    J = pr.jacobian(np.zeros(pr.p), 1e-3 * sig).reshape(cand.n, pr.m, pr.p) * sig  # in prior sigmas
    info = np.eye(pr.p)
    if base is not None and base.n:
        pb = _Problem(plant, base, kinematics, towers, tension_noise, model_sigma_m, 4,
                      pose_errors=errors_at(base.T_W_R))
        Jb = pb.jacobian(np.zeros(pb.p), 1e-3 * sig) * sig
        info = info + Jb.T @ Jb
    base_logdet = np.linalg.slogdet(info)[1]
    poses = np.unique(which)
    rows = {i: J[which == i].reshape(-1, pr.p) for i in poses}
    chosen, gains = [], []
    Sigma = np.linalg.inv(info)
    for _ in range(min(n_poses, len(poses))):
        best, best_g = None, -np.inf
        for i in poses:
            if i in chosen:
                continue
            Ji = rows[i]
            g = 0.5 * np.linalg.slogdet(np.eye(len(Ji)) + Ji @ Sigma @ Ji.T)[1]
            if g > best_g:
                best, best_g = i, g
        chosen.append(best)
        gains.append(best_g)
        Ji = rows[best]
        info = info + Ji.T @ Ji
        Sigma = np.linalg.inv(info)
    total = 0.5 * (np.linalg.slogdet(info)[1] - base_logdet)
    T_all = np.asarray(candidates_T_W_R, float).reshape(-1, 4, 4)
    # visiting order: nearest neighbour (by the receiver's centre) from the start
    left = list(range(len(chosen)))
    here = T_all[chosen[0], :3, 3] if start_T_W_R is None else np.asarray(start_T_W_R, float)[:3, 3]
    visit = []
    while left:
        j = min(left, key=lambda q: np.linalg.norm(T_all[chosen[q], :3, 3] - here))
        visit.append(j)
        left.remove(j)
        here = T_all[chosen[j], :3, 3]
    idx = np.array([chosen[j] for j in visit])
    return CalibrationDesign(T_all[idx], idx, np.array([gains[j] for j in visit]), np.array(visit), float(total),
                             {"candidates": int(len(poses)), "phases": int(phases), "amplitude_n": float(amplitude_n),
                              "kinematics": kinematics, "towers": towers,
                              "pose_errors": None if pr.E is None else pr.E.kind})

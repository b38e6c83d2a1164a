"""cdpr.identify: the robot's parameters from measured poses, lengths and tensions, on known truth."""

import numpy as np
import pytest

from cabletrack.cdpr.identify import Prior, Samples, _Problem, TensionNoise, identify
from cabletrack.control.nominal import nominal_model
from cabletrack.optics import trajectory
from cabletrack.sim.twin import TruePlant, TwinErrors
from cabletrack.sun import day_times


@pytest.fixture(scope="module")
def day_poses(mosaic):
    """Aim poses of June 21 every 20 min, each also moved by +-0.5 m (a richer set of cable directions)."""
    times = day_times("2026-06-21", mosaic.site.timezone, "20min")
    _, a = trajectory(mosaic, times, trackable_only=True)
    rng = np.random.default_rng(3)
    T = np.repeat(a.T_W_R, 2, axis=0)
    T[1::2, :3, 3] += rng.uniform(-0.5, 0.5, (len(a.T_W_R), 3))
    return T


def _nominal_samples(plant, T, kinematics):
    mdl = nominal_model(plant, kinematics)
    ik = [mdl.ik(t, np.zeros(3)) for t in T]
    stow = np.eye(4)
    stow[:3, 3] = plant.receiver.stow_position_m
    home = nominal_model(plant, kinematics).ik(stow, np.zeros(3)).unstretched_lengths
    return np.array([r.unstretched_lengths for r in ik]), np.array([r.tensions for r in ik]), home


def _perturbed_commands(pr, home, *, seed):
    """A perturbed model's parameters (exits 30 mm, EA 20 %, offsets 5 mm, drums 0.2 %; seeded) and
    the drum commands that pay its lengths out at the problem's poses."""
    rng = np.random.default_rng(seed)
    th = np.zeros(pr.p)
    x = th.reshape(8, 7)
    x[:, :3] = rng.uniform(-0.03, 0.03, (8, 3))
    x[:, 3] = rng.uniform(-0.2, 0.2, 8)
    x[:, 5] = rng.uniform(-0.005, 0.005, 8)
    x[:, 6] = rng.uniform(-0.002, 0.002, 8)
    L = pr.model_lengths(th)
    _, _, _, off, drum, _ = pr.unpack(th)
    return th, home + (L / pr.thermal[:, None] - off - home) / (1 + drum)


def test_perturbed_model_recovered_exactly(mosaic, day_poses):
    """Noise-free samples of a perturbed nominal model (straight cables, rigid towers): every
    parameter the data determine comes back to rounding (seed 1)."""
    T = day_poses
    cmd0, ten, home = _nominal_samples(mosaic, T, "straight")
    pr = _Problem(mosaic, Samples(T, cmd0, ten, home), "straight", "rigid", TensionNoise(), 0.0, 1)
    th, cmd = _perturbed_commands(pr, home, seed=1)
    s = Samples(T, cmd, ten, home, pose_sigma=(1e-9, 1e-8))
    r = identify(mosaic, s, kinematics="straight", towers="rigid", tension_noise=TensionNoise(1e-9, 1e-6),
                 model_sigma_m=1e-9)
    err = r.estimate - th
    mass = np.array(["mass" in n for n in r.names])  # straight cables have no weight: mass is not seen
    assert np.all(np.abs(err[~mass]) < 1e-6 * np.maximum(r.prior_sigma[~mass], 1e-3)), np.abs(err).max()
    assert all(set(w["parameters"]) <= {n for n in r.names if "mass" in n} for w in r.weak)
    assert len(r.weak) == 8  # one per cable: its linear mass
    assert r.info["rms_mm"] < 1e-6


def _twin_samples(plant, T, true, noise_rng=None, pose_sigma=(1e-4, 1e-3), cells=(0.01, 20.0)):
    """Samples from the twin's true plant: its own IK (cdpr, the true exits, EA and towers) at the poses,
    and the drum commands that pay those lengths out through the true drums, homing and heat."""
    dT = 5.0
    Ts, cmds, tens = [], [], []
    r_rel = true.drum_radius_m / plant.winch.drum_radius_m
    thermal = 1 + plant.cable.thermal_expansion_per_k * dT
    for t in T:
        r = true.model.ik(t, np.zeros(3))
        if not bool(r.feasible):
            continue
        L = np.asarray(r.unstretched_lengths)
        cmds.append(true.home_lengths_m + (L / thermal - true.homing_offset_m - true.home_lengths_m) / r_rel)
        Ts.append(np.asarray(t))
        tens.append(np.asarray(r.tensions))
    Ts, tens = np.array(Ts), np.array(tens)
    assert len(Ts) > 0.8 * len(T)
    cov = None
    if noise_rng is not None:
        from cabletrack.geometry import R_from_rvec

        Ts = Ts.copy()
        for k in range(len(Ts)):
            Ts[k, :3, :3] = R_from_rvec(noise_rng.normal(0, pose_sigma[0], 3)) @ Ts[k, :3, :3]
            Ts[k, :3, 3] += noise_rng.normal(0, pose_sigma[1], 3)
        tens = tens * (1 + cells[0] * noise_rng.standard_normal(tens.shape)) + cells[1] * noise_rng.standard_normal(tens.shape)
        cov = np.tile(np.diag([pose_sigma[0] ** 2] * 3 + [pose_sigma[1] ** 2] * 3), (len(Ts), 1, 1))
    temp = np.full(len(Ts), plant.site.temperature_c + dT)
    return Samples(Ts, np.array(cmds), tens, true.home_lengths_m, pose_covariance=cov, temperature_c=temp)


def _truth(true, plant):
    x = np.zeros((8, 7))
    x[:, :3] = true.exit_offsets_m
    x[:, 3] = true.ea_n / plant.cable.ea_n - 1
    x[:, 4] = true.linear_mass_kg_per_m / plant.cable.linear_mass_kg_per_m - 1
    x[:, 5] = true.homing_offset_m
    x[:, 6] = true.drum_radius_m / plant.winch.drum_radius_m - 1
    return np.concatenate([x.ravel(), true.tower_stiffness - 1])


@pytest.fixture(scope="module")
def twin(mosaic):
    errors = TwinErrors(camera_position_sigma_m=0, camera_rotation_sigma_rad=0, hose_rel=0.3)
    return TruePlant(mosaic, errors, np.random.default_rng(7), kinematics="straight", towers="compliant")


def test_twin_noise_free(mosaic, day_poses, twin):
    """The twin's true plant (its own IK: cdpr with the true exits, EA and compliant towers, seed 7),
    no noise: the exits within 0.5 mm, EA within 0.5 %, the towers' stiffness within 2 %."""
    s = _twin_samples(mosaic, day_poses, twin)
    s.pose_sigma = (1e-7, 1e-6)
    r = identify(mosaic, s, kinematics="straight", towers="compliant", tension_noise=TensionNoise(1e-7, 1e-4),
                 model_sigma_m=1e-7)
    err = (r.estimate - _truth(twin, mosaic))
    e = err[:56].reshape(8, 7)
    # not to rounding: the true towers' flexibility is at the true exits' heights (up to 5 cm off),
    # the model's at the nominal ones; the lengths fit to 1 um (measured: exits 0.16 mm, EA 0.22 %,
    # towers 0.46 %)
    assert r.info["rms_mm"] < 0.005
    assert np.abs(e[:, :3]).max() < 5e-4
    assert np.abs(e[:, 3]).max() < 5e-3
    assert np.abs(err[56:]).max() < 0.02


def test_twin_with_noise_within_sigma(mosaic, day_poses, twin):
    """With the sensors' noise (pose 1 mm / 0.1 mrad per axis, load cells 1 % + 20 N; seed 11) every
    parameter the data determine is within 4 of its predicted sigmas of the truth."""
    s = _twin_samples(mosaic, day_poses, twin, noise_rng=np.random.default_rng(11))
    r = identify(mosaic, s, kinematics="straight", towers="compliant")
    z = (r.estimate - _truth(twin, mosaic)) / r.sigma
    seen = r.sigma < 0.5 * r.prior_sigma
    assert seen.sum() > 30
    assert np.abs(z[seen]).max() < 4, (np.array(r.names)[seen][np.argmax(np.abs(z[seen]))], np.abs(z[seen]).max())
    assert r.info["chi2_per_dof"] < 2


def test_one_pose_is_not_enough(mosaic, day_poses):
    """At one pose, the exit along the cable, the length offset and the drum are one number per cable:
    reported as weak combinations (at least 4 per cable)."""
    T = np.repeat(day_poses[10:11], 5, axis=0)
    cmd, ten, home = _nominal_samples(mosaic, T, "straight")
    r = identify(mosaic, Samples(T, cmd, ten, home), kinematics="straight", towers="rigid")
    assert len(r.weak) >= 4 * 8
    assert np.allclose(r.estimate, 0, atol=1e-3 * r.prior_sigma.max())


def test_information_gain_prefers_a_new_pose(mosaic, day_poses):
    """After samples at one pose, another pose of the day teaches more than the same pose again."""
    from cabletrack.cdpr.identify import information_gain

    T = np.repeat(day_poses[10:11], 5, axis=0)
    cmd, ten, home = _nominal_samples(mosaic, T, "straight")
    r = identify(mosaic, Samples(T, cmd, ten, home), kinematics="straight", towers="rigid")
    cand_T = day_poses[[10, 2, 30]]
    c_cmd, c_ten, _ = _nominal_samples(mosaic, cand_T, "straight")
    g = information_gain(mosaic, r, Samples(cand_T, c_cmd, c_ten, home), kinematics="straight", towers="rigid")
    assert g.shape == (3,) and np.all(g >= 0)
    assert g[1] > 2 * g[0] and g[2] > 2 * g[0], g


def test_without_a_prior_unseen_parameters_have_infinite_sigma(mosaic, day_poses):
    """prior=None: straight cables do not see the ropes' mass, whose sigmas are infinite; the rest finite."""
    T = day_poses[::3]
    cmd, ten, home = _nominal_samples(mosaic, T, "straight")
    r = identify(mosaic, Samples(T, cmd, ten, home), kinematics="straight", towers="rigid", prior=None)
    mass = np.array(["mass" in n for n in r.names])
    assert np.all(np.isinf(r.sigma[mass])) and np.all(np.isfinite(r.sigma[~mass]))


def _with_pose_errors(T_true, d):
    """Measured poses (n, 4, 4) that err from the true ones by d (n, 6) (rotation vector about the
    centre [rad], translation [m]; left perturbation in W, measured minus true)."""
    from cabletrack.geometry import R_from_rvec

    T = np.array(T_true, float).copy()
    T[:, :3, :3] = R_from_rvec(d[:, :3]) @ T[:, :3, :3]
    T[:, :3, 3] += d[:, 3:]
    return T


def _camera_errors(plant, seed, rotation_rad=1e-4, position_m=3e-3):
    rng = np.random.default_rng(seed)
    n = len(plant.cameras)
    return np.column_stack([rng.normal(0, rotation_rad, (n, 3)), rng.normal(0, position_m, (n, 3))]).ravel()


def test_camera_errors_noise_free(mosaic, day_poses):
    """Noise-free samples of a perturbed model (straight cables, rigid towers, seed 2) whose measured
    poses carry the bias of cameras off by 0.1 mrad and 3 mm per axis (seed 5, through the pose solve's
    sensitivity): with the cameras' errors in the fit the lengths fit to rounding, EA, offsets and drums
    come back exactly, and the exits as the true ones up to a rigid motion (a common motion of the
    cameras, the world and the exits is not in the data): every distance between two exits exact."""
    from cabletrack.pose.sensitivity import camera_pose_errors

    T = day_poses
    cmd0, ten, home = _nominal_samples(mosaic, T, "straight")
    pr = _Problem(mosaic, Samples(T, cmd0, ten, home), "straight", "rigid", TensionNoise(), 0.0, 1)
    th, cmd = _perturbed_commands(pr, home, seed=2)
    beta = _camera_errors(mosaic, 5)
    # the sensitivity at the true poses, for both the bias and the fit: at the measured ones an LED on
    # its cone's edge may be seen or not, which is not the fit's to undo
    errors = camera_pose_errors(mosaic, T)
    d = errors.sensitivity @ beta
    assert 1e-3 < np.abs(d[:, 3:]).max() < 2e-2 and np.abs(d[:, :3]).max() > 3e-4  # mm and mrad: a real bias
    Tm = _with_pose_errors(T, d)
    s = Samples(Tm, cmd, ten, home, pose_sigma=(1e-9, 1e-8))
    r0 = identify(mosaic, s, kinematics="straight", towers="rigid", tension_noise=TensionNoise(1e-9, 1e-6),
                  model_sigma_m=1e-9)
    assert r0.info["rms_mm"] > 0.1  # without them the bias does not fit
    r = identify(mosaic, s, kinematics="straight", towers="rigid", tension_noise=TensionNoise(1e-9, 1e-6),
                 model_sigma_m=1e-9, pose_errors=errors, max_nfev=60)
    assert r.names[56:62] == [f"cam_{a}[{mosaic.cameras[0].name}]" for a in ("rx", "ry", "rz", "x", "y", "z")]
    assert r.info["rms_mm"] < 1e-3, r.info["rms_mm"]
    err = (r.estimate[:56] - th).reshape(8, 7)
    assert np.abs(err[:, 3]).max() < 1e-4 and np.abs(err[:, 5]).max() < 1e-6 and np.abs(err[:, 6]).max() < 1e-7
    X_true = mosaic.exit_points_m + th.reshape(8, 7)[:, :3]
    X_est = mosaic.exit_points_m + r.cable_parameters(8)["exit_offsets_m"]
    dist = lambda X: np.linalg.norm(X[:, None] - X[None], axis=-1)  # noqa: E731
    assert np.abs(dist(X_est) - dist(X_true)).max() < 2e-5, np.abs(dist(X_est) - dist(X_true)).max()


def test_camera_errors_make_the_sigmas_honest(mosaic, day_poses, twin):
    """The twin's samples with noise (0.3 mm, 0.03 mrad per axis; seed 11), measured through cameras off by
    0.1 mrad and 3 mm per axis (seed 6): without the cameras' errors in the fit some parameter is off
    by more than 4 of its sigmas and the lengths fit worse than their noise; with them every parameter
    the data determine is within 4 and the fit is as good as the noise."""
    from cabletrack.pose.sensitivity import camera_pose_errors

    s = _twin_samples(mosaic, day_poses, twin, noise_rng=np.random.default_rng(11), pose_sigma=(3e-5, 3e-4))
    beta = _camera_errors(mosaic, 6)
    s.T_W_R = _with_pose_errors(s.T_W_R, camera_pose_errors(mosaic, s.T_W_R).sensitivity @ beta)
    truth = _truth(twin, mosaic)
    p = len(truth)
    r0 = identify(mosaic, s, kinematics="straight", towers="compliant")
    z0 = np.abs(r0.estimate - truth) / r0.sigma
    assert z0[r0.sigma < 0.5 * r0.prior_sigma].max() > 4
    r = identify(mosaic, s, kinematics="straight", towers="compliant", pose_errors=camera_pose_errors(mosaic, s.T_W_R))
    z = np.abs(r.estimate[:p] - truth) / r.sigma[:p]
    seen = r.sigma[:p] < 0.5 * r.prior_sigma[:p]
    assert seen.sum() > 24
    assert z[seen].max() < 4, (np.array(r.names)[:p][seen][np.argmax(z[seen])], z[seen].max())
    assert r.info["chi2_per_dof"] < 1.2 < 1.5 < r0.info["chi2_per_dof"]  # measured: 0.84 and 2.2


def test_design_calibration_is_greedy_d_optimal(mosaic):
    """design_calibration (straight cables, rigid towers, no excitation): its first pose is the
    candidate of largest information_gain over the prior (an independent evaluation of the same
    criterion), and its total is the sum of its gains (log det's chain rule); with the excitation a
    pose teaches more than without it."""
    from cabletrack.cdpr.identify import Identification, design_calibration, excitation_samples, information_gain

    times = day_times("2026-12-21", mosaic.site.timezone, "1h")
    _, a = trajectory(mosaic, times, trackable_only=True)
    mdl = nominal_model(mosaic, "straight")
    kw = dict(kinematics="straight", towers="rigid")
    d1 = design_calibration(mosaic, mdl, a.T_W_R, 1, amplitude_n=0.0, **kw)
    s, _ = excitation_samples(mdl, a.T_W_R, amplitude_n=0.0)
    sig = Prior().sigmas(8, 0)
    prior_only = Identification([], [], np.zeros(56), np.diag(sig ** 2), sig, sig, np.zeros(56), [])
    g = information_gain(mosaic, prior_only, s, **kw)
    assert d1.index[0] == int(np.argmax(g)) and d1.gain_nat[0] == pytest.approx(g.max(), rel=1e-6)
    d3 = design_calibration(mosaic, mdl, a.T_W_R, 3, amplitude_n=0.0, **kw)
    assert len(set(d3.index)) == 3 and d3.total_nat == pytest.approx(d3.gain_nat.sum(), rel=1e-9)
    assert d3.gain_nat[np.argsort(d3.order)][0] == pytest.approx(g.max(), rel=1e-6)
    dx = design_calibration(mosaic, mdl, a.T_W_R, 3, amplitude_n=2000.0, **kw)
    assert dx.total_nat > d3.total_nat

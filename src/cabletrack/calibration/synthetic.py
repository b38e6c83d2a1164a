"""Simulated observations for testing and benchmarking the network's self-calibration.

The receiver's LEDs (``plant.led_positions_m``) move along a day's trajectory
(``cabletrack.optics.day_trajectory``) with a random spin about the receiver's axis (a free
degree of freedom) and a few centimetres of positioning error; fixed reference targets stand
around the field. A LED is seen by the rule of ``cabletrack.camera.visibility`` (the pose's and the
simulated observations' too): the camera within its half-intensity cone, the sight line clear of the
receiver's body, the point in front of the camera and inside its image; pixel noise is Gaussian,
outliers are gross offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabletrack.calibration.observations import Intrinsics, ObservationSet
from cabletrack.camera.visibility import emitter_visibility
from cabletrack.geometry.transforms import R_from_rvec, compose, invert, transform_points

__all__ = ["Simulation", "default_reference_targets", "simulate_receiver_observations"]

TARGET_ID_BASE = 1000


def default_reference_targets(n: int = 12, radius_m: float = 13.0) -> np.ndarray:
    """(n, 3) reference target positions in W [m] around the mosaic-30m field (an assumption:
    beacons on posts at the edge of the mirror field, every 360/n degrees, at heights cycling
    through 0.5, 6 and 12 m, so that the datum's rotation is well determined in all three axes)."""
    ang = np.arange(n) * 2 * np.pi / n + np.pi / n
    z = np.array([0.5, 6.0, 12.0])[np.arange(n) % 3]
    return np.stack([radius_m * np.cos(ang), radius_m * np.sin(ang), z], axis=1)


@dataclass
class Simulation:
    """Observations and their truth: T_C_W (n_cam, 4, 4), points X_W (n_points, 3), targets in W
    (true and as surveyed), which observations are outliers, and the cameras' intrinsics."""

    obs: ObservationSet
    T_C_W: np.ndarray
    X_W: np.ndarray
    targets_W: np.ndarray
    targets_surveyed_W: np.ndarray
    target_ids: np.ndarray
    outlier: np.ndarray
    intrinsics: dict


def simulate_receiver_observations(plant, *, date="2026-06-21", step="10min", noise_px: float = 0.2,
                                   outlier_fraction: float = 0.01, position_noise_m: float = 0.03,
                                   targets_W=None, survey_sigma_m: float = 0.001, seed: int = 0,
                                   max_frames: int | None = None, frames_per_pose: int = 1,
                                   targets_every_frame: bool = True) -> Simulation:
    """Simulate the cameras watching the receiver's LEDs over a day, plus fixed reference targets.

    Parameters
    ----------
    plant : a Plant with cameras and receiver LEDs.
    date, step : the day and the sampling step of ``day_trajectory``.
    noise_px : Gaussian pixel noise per axis [px].
    outlier_fraction : fraction of observations replaced by gross errors (5 to 50 px away).
    position_noise_m : standard deviation of the receiver's position about its aim pose [m].
    targets_W : (n_t, 3) reference targets in W [m] (default :func:`default_reference_targets`).
    survey_sigma_m : survey standard deviation of the targets per axis [m].
    max_frames : keep at most this many poses (evenly spaced).
    frames_per_pose : repeat each aim pose with fresh random spin and position (more frames).
    targets_every_frame : the targets are detected in every frame, each time with fresh noise (a
        blinking beacon watched all day; its random noise averages, a systematic bias would not),
        else once per camera.
    """
    from cabletrack.camera import cameras_from_plant
    from cabletrack.optics import day_trajectory

    rng = np.random.default_rng(seed)
    cams = cameras_from_plant(plant)
    times, aim = day_trajectory(plant, date, step)
    T_W_R = np.asarray(aim.T_W_R)
    if max_frames is not None and len(T_W_R) > max_frames:
        keep = np.linspace(0, len(T_W_R) - 1, max_frames).round().astype(int)
        T_W_R = T_W_R[keep]
        times = times[keep]
    T_W_R = np.repeat(T_W_R, frames_per_pose, axis=0)
    times = list(np.repeat(np.asarray([t.isoformat() for t in times]), frames_per_pose))
    n_f = len(T_W_R)
    spin = R_from_rvec(np.stack([np.zeros(n_f), np.zeros(n_f), rng.uniform(-np.pi, np.pi, n_f)], axis=1))
    T_spin = np.tile(np.eye(4), (n_f, 1, 1))
    T_spin[:, :3, :3] = spin
    T = compose(T_W_R, T_spin)
    T[:, :3, 3] += rng.normal(scale=position_noise_m, size=(n_f, 3))
    leds_R = plant.led_positions_m
    dirs_R = plant.led_directions
    half = np.deg2rad(np.array([l.half_angle_deg for l in plant.receiver.leds]))
    n_l = len(leds_R)
    P = transform_points(T[:, None], leds_R[None])  # (n_f, n_l, 3)
    tg = default_reference_targets() if targets_W is None else np.asarray(targets_W, float)
    n_t = len(tg)
    rows = []  # (frame, cam, id, x, y, sigma)
    for c, cam in enumerate(cams):
        uv, valid = cam.project(P.reshape(-1, 3), within_image=True)
        centre = cam.centre_W
        centre_R = transform_points(invert(T), centre)  # (n_f, 3): the camera seen from each frame's R
        seen = emitter_visibility(centre_R[:, None], leds_R[None], dirs_R[None], np.cos(half)[None],
                                  body_radius_m=plant.receiver.diameter_m / 2,
                                  body_half_length_m=plant.receiver.length_m / 2)
        ok = valid & seen.visible.reshape(-1)
        idx = np.flatnonzero(ok)
        f, l = np.divmod(idx, n_l)
        rows.append(np.stack([f, np.full(len(f), c), l, uv[idx, 0], uv[idx, 1], np.full(len(f), noise_px)], axis=1))
        uvt, vt = cam.project(tg, within_image=True)
        it = np.flatnonzero(vt)
        tf = np.arange(n_f) if targets_every_frame else np.zeros(1, int)
        ff, ii = np.repeat(tf, len(it)), np.tile(it, len(tf))
        rows.append(np.stack([ff, np.full(len(ff), c), TARGET_ID_BASE + ii, uvt[ii, 0], uvt[ii, 1],
                              np.full(len(ff), noise_px)], axis=1))
    rows = np.concatenate(rows)
    rows[:, 3:5] += rng.normal(scale=noise_px, size=(len(rows), 2))
    outlier = rng.random(len(rows)) < outlier_fraction
    ang = rng.uniform(0, 2 * np.pi, int(outlier.sum()))
    mag = rng.uniform(5.0, 50.0, int(outlier.sum()))
    rows[outlier, 3] += mag * np.cos(ang)
    rows[outlier, 4] += mag * np.sin(ang)
    from cabletrack.calibration.observations import _from_records

    names = [c.name for c in cams]
    sizes = np.array([[c.width, c.height] for c in cams])
    intr = {c.name: Intrinsics(K=np.array(c.K), dist=np.array(c.dist), width=c.width, height=c.height) for c in cams}
    tids = TARGET_ID_BASE + np.arange(n_t)
    obs = _from_records(names, sizes, rows, times, set(tids.tolist()),
                        {"format": "simulated", "plant": plant.name, "date": str(date), "seed": seed}, intr)
    # truth per point
    X = np.zeros((obs.n_points, 3))
    st = obs.point_frame < 0
    num = obs.point_id.astype(int)  # the simulated ids are integers
    X[st] = tg[num[st] - TARGET_ID_BASE]
    X[~st] = P[obs.point_frame[~st], num[~st]]
    # outlier flags follow the row order of _from_records (rows are kept in order)
    surveyed = tg + rng.normal(scale=survey_sigma_m, size=tg.shape)
    return Simulation(obs, np.stack([c.T_C_W for c in cams]), X, tg, surveyed, tids, outlier, intr)


@dataclass
class RingRig:
    """A small synthetic network: cameras on a ring looking at the centre, points in a cube."""

    obs: ObservationSet
    T_C_W: np.ndarray
    X_W: np.ndarray
    K: np.ndarray
    dist: np.ndarray
    intrinsics: dict


def ring_rig(*, n_cameras: int = 4, n_points: int = 200, radius_m: float = 4.0, cube_m: float = 2.0,
             focal_px: float = 800.0, size_px=(752, 480), dist=(0.0, 0.0, 0.0, 0.0, 0.0), noise_px: float = 0.0,
             aim_jitter_m: float = 0.6, seed: int = 0) -> RingRig:
    """Cameras (pinhole, OpenCV distortion ``dist``) evenly on a horizontal ring of ``radius_m``
    at heights alternating +-0.5 m, each aimed at a point within ``aim_jitter_m`` of the origin
    (optical axes that all meet in one point are a critical configuration for focal length
    self-calibration: Sturm, "On focal length calibration from two views", CVPR 2001);
    ``n_points`` uniform in a cube of
    side ``cube_m`` at the origin, one point per frame (a wand LED, id 0); Gaussian noise."""
    from cabletrack.calibration.observations import _from_records
    from cabletrack.camera import CameraModel

    rng = np.random.default_rng(seed)
    W, H = size_px
    K = np.array([[focal_px, 0, (W - 1) / 2], [0, focal_px, (H - 1) / 2], [0, 0, 1.0]])
    Ts, cams = [], []
    for c in range(n_cameras):
        a = 2 * np.pi * c / n_cameras + 0.3
        pos = np.array([radius_m * np.cos(a), radius_m * np.sin(a), 0.5 if c % 2 else -0.5])
        aim = rng.uniform(-aim_jitter_m, aim_jitter_m, 3)
        z = (aim - pos) / np.linalg.norm(aim - pos)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.vstack([x, y, z])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ pos
        Ts.append(T)
        cams.append(CameraModel(f"cam{c}", "pinhole", W, H, K, np.asarray(dist, float), T))
    X = rng.uniform(-cube_m / 2, cube_m / 2, (n_points, 3))
    rows = []
    for c, cam in enumerate(cams):
        uv, ok = cam.project(X, within_image=True)
        f = np.flatnonzero(ok)
        rows.append(np.stack([f, np.full(len(f), c), np.zeros(len(f)), uv[f, 0], uv[f, 1],
                              np.full(len(f), max(noise_px, 1e-3) if noise_px > 0 else 1.0)], axis=1))
    rows = np.concatenate(rows)
    rows[:, 3:5] += rng.normal(scale=noise_px, size=(len(rows), 2)) if noise_px > 0 else 0.0
    names = [c.name for c in cams]
    intr = {c.name: Intrinsics(K=K.copy(), dist=np.asarray(dist, float), width=W, height=H) for c in cams}
    obs = _from_records(names, np.tile([W, H], (n_cameras, 1)), rows, [None] * n_points, set(),
                        {"format": "simulated-ring", "seed": seed})
    Xp = X[obs.point_frame]
    return RingRig(obs, np.stack(Ts), Xp, K, np.asarray(dist, float), intr)

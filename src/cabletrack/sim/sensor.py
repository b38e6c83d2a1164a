"""The twin's pose sensor: what the camera network would report for the receiver's true pose.

Fast mode: the LEDs are projected through the TRUE cameras (calibration errors included) with
centroid noise, occlusion by the receiver's body and spurious blobs
(``cabletrack.sim.observations.simulate_observations``); the pose is then estimated with the CALIBRATED cameras,
starting from the controller's prediction (``cabletrack.pose.estimate_pose``: identification and
solve, as on the plant). Faults act here: a lost camera gives no blobs, a dead LED is not seen, a burst of bad
measurements replaces the estimate by a confident wrong pose.

Image mode (``mode='images'``): the frames are rendered and the blobs detected
(``cabletrack.sim.render`` and ``cabletrack.vision.detect_leds``).
"""

from __future__ import annotations

import logging

import numpy as np

from cabletrack.camera import cameras_from_plant
from cabletrack.control.controller import Measurement
from cabletrack.exchange.observations import Observations
from cabletrack.exchange.targets import target_id
from cabletrack.pose import LedLayout, estimate_pose
from cabletrack.sim.observations import simulate_observations
from cabletrack.sim.render import render_view
from cabletrack.vision import detect_leds

log = logging.getLogger(__name__)

MODES = ("fast", "images")


class PoseSensor:
    """plant: nominal Plant (its cameras are the calibrated ones); camera_T_C_W_true: (c, 4, 4) the true
    extrinsics; rng: Generator; mode: 'fast' | 'images'; noise_px: centroid noise [px]; spurious: mean
    spurious blobs per camera and frame; assumed_sigma_px: the centroid sigma the solver is told [px]
    (covers noise and calibration error; 0.5 px by default)."""

    def __init__(self, plant, camera_T_C_W_true, rng: np.random.Generator, *, mode: str = "fast",
                 noise_px: float = 0.2, spurious: float = 0.5, assumed_sigma_px: float = 0.5):
        if mode not in MODES:
            raise ValueError(f"sensor mode must be one of {MODES}, got {mode!r}")
        self.plant, self.rng, self.mode = plant, rng, mode
        self.noise_px, self.spurious, self.assumed_sigma_px = noise_px, spurious, assumed_sigma_px
        self.calibrated = cameras_from_plant(plant)
        self.true = [c.with_pose(T) for c, T in zip(self.calibrated, camera_T_C_W_true)]
        self.layout = LedLayout.from_plant(plant)
        self._frame = 0
        self.backend = "estimate_pose"

    def _observe(self, T_true, dead_leds, lost_cameras):
        layout = self.layout
        if dead_leds:
            keep = ~np.isin(layout.ids, list(dead_leds))
            layout = LedLayout(layout.positions_m[keep], layout.directions[keep],
                                         layout.half_angle_rad[keep], layout.ids[keep],
                                         layout.body_radius_m, layout.body_half_length_m)
            id_map = np.flatnonzero(keep)
        obs = simulate_observations(self.true, layout, T_true, self.rng, noise_px=self.noise_px,
                                    spurious=self.spurious)
        for name in lost_cameras:
            obs.uv[name] = np.zeros((0, 2))
            obs.sigma_px[name] = np.zeros(0)
            obs.truth_led[name] = np.zeros(0, int)
        # The detector does not know its noise: the solver uses its own assumed centroid sigma
        # (``assumed_sigma_px``, which must also cover the calibration's reprojection error).
        obs.sigma_px = {k: np.full(len(v), self.assumed_sigma_px) for k, v in obs.uv.items()}
        # Truth labels index the reduced layout: map them back to the full layout's LED indices
        # (the same indices when no LED is dead).
        if dead_leds:
            obs.truth_led = {k: np.where(v >= 0, id_map[np.maximum(v, 0)], -1) for k, v in obs.truth_led.items()}
        return obs

    def _observe_images(self, T_true, dead_leds, lost_cameras, sun_vector):
        """Image mode: render each true camera's frame (dead LEDs dark) and detect the blobs."""
        plant = self.plant
        if dead_leds:  # a dead LED emits nothing: render a receiver without it
            leds = [l for l in plant.receiver.leds if l.id not in dead_leds]
            plant = plant.model_copy(update={"receiver": plant.receiver.model_copy(update={"leds": leds})})
        obs = Observations(uv={}, sigma_px={})
        self._frame += 1
        for k, cam in enumerate(self.true):
            if cam.name in lost_cameras:
                obs.uv[cam.name], obs.sigma_px[cam.name] = np.zeros((0, 2)), np.zeros(0)
                continue
            seed = int(self.rng.integers(2**31))
            img = render_view(plant, cam, T_true, sun_vector, seed=seed).image
            det = detect_leds(img, expected_shape=(cam.height, cam.width))
            obs.uv[cam.name] = np.column_stack([det.x, det.y]).reshape(-1, 2)
            obs.sigma_px[cam.name] = np.maximum(np.asarray(det.sigma_px, float), self.assumed_sigma_px)
        return obs

    def measure(self, T_true, T_prior, *, dead_leds=(), lost_cameras=(), bad_offset_m: float = 0.0,
                sun_vector=None):
        """A Measurement of the true pose T_true (4, 4), solved from the prior T_prior (4, 4);
        sun_vector (3,) for image mode's rendering (None: night sky).

        Returns (Measurement, info dict with n_cameras, n_leds and rms_px)."""
        dead_leds = {target_id(i, "dead LED id") for i in dead_leds}
        if self.mode == "images":
            obs = self._observe_images(T_true, dead_leds, lost_cameras, sun_vector)
        else:
            obs = self._observe(T_true, dead_leds, lost_cameras)
        res, _ = estimate_pose(self.calibrated, self.plant.led_positions_m, obs, prior=T_prior, layout=self.layout)
        T = np.asarray(res.T_W_R, dtype=float)
        cov = None if res.covariance is None else np.asarray(res.covariance, dtype=float)
        info = {"n_cameras": int(res.cameras_used), "n_leds": int(res.leds_used), "rms_px": float(res.rms_px),
                "bad": False}
        if bad_offset_m > 0 and res.valid:
            d = self.rng.standard_normal(3)
            T = T.copy()
            T[:3, 3] += bad_offset_m * d / np.linalg.norm(d)
            info["bad"] = True
        return Measurement(bool(res.valid), T, cov, "" if res.valid else str(res.reason)), info

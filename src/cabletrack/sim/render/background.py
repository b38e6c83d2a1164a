"""The frame's background: clear sky with its aureole, the mirror field reflecting it, the ground.
"""

from __future__ import annotations

import cv2
import numpy as np

from cabletrack.camera import CameraModel

from .models import SceneModel


def background(cam: CameraModel, s, scene: SceneModel, grid_px: int, band_nm: float, field_xy=(0.0, 0.0),
                field_radius_m: float = 15.0):
    """In-band radiance [W m^-2 sr^-1] over the frame from a coarse grid of rays."""
    H, W = cam.height, cam.width
    gx = np.arange(0, W + grid_px, grid_px, dtype=float)
    gy = np.arange(0, H + grid_px, grid_px, dtype=float)
    uv = np.stack(np.meshgrid(gx, gy), axis=-1)
    rays_C, valid = cam.unproject(uv)
    R_W_C = cam.T_C_W[:3, :3].T
    rays = np.where(valid[..., None], rays_C, [0.0, 0.0, 1.0]) @ R_W_C.T
    centre = -R_W_C @ cam.T_C_W[:3, 3]
    L_sky = scene.sky_radiance_w_m2_sr_nm * band_nm
    E_sun = scene.sun_spectral_irradiance_w_m2_nm * band_nm

    def sky(d):
        if s is None:
            return np.full(d.shape[:-1], 0.05 * L_sky)
        gamma = np.arccos(np.clip(d @ s, -1, 1))
        return L_sky * (1 + scene.aureole_gain * np.exp(-gamma / scene.aureole_width_rad)) * (d[..., 2] > 0)

    L = sky(rays)
    down = rays[..., 2] < -1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(down, -centre[2] / rays[..., 2], np.nan)
    hit = centre[None, None] + t[..., None] * rays
    r_plan = np.hypot(hit[..., 0] - field_xy[0], hit[..., 1] - field_xy[1])
    sun_up = 0.0 if s is None else max(float(s[2]), 0.0)
    ground = scene.ground_albedo * E_sun * sun_up / np.pi
    refl = rays * np.array([1.0, 1.0, -1.0])
    mirror = scene.mirror_reflectance * sky(refl)
    L = np.where(down, np.where(r_plan <= field_radius_m, mirror, ground), L)
    return _interp_grid(L.astype(np.float32), grid_px, H, W)


def _interp_grid(L, grid_px, H, W):
    """Bilinear interpolation of values at grid nodes (0, g, 2g, ...) to every pixel."""
    ys = np.arange(H, dtype=np.float32) / grid_px
    xs = np.arange(W, dtype=np.float32) / grid_px
    mx, my = np.meshgrid(xs, ys)
    return cv2.remap(L, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

"""The plant's structure in a frame: the towers, the receiver's body (lit by the concentrated flux,
with the coil's highlight) and the cables, drawn over what lies behind them."""

from __future__ import annotations

import cv2
import numpy as np

from cabletrack.camera import CameraModel
from cabletrack.geometry import invert, transform_points

from .lines import polyline, tower_width
from .models import SceneModel


def draw_towers(img, plant, cam: CameraModel, s, scene: SceneModel, e_per_L: float, E_sun: float,
                band_nm: float) -> None:
    """Each tower as a vertical bar of its width at its mean distance, into ``img`` [e-] in place."""
    K_W = -cam.T_C_W[:3, :3].T @ cam.T_C_W[:3, 3]
    f_px = float(cam.K[0, 0])
    for t in plant.towers:
        base = np.asarray(t.base_m, float)
        top = base + [0, 0, t.height_m]
        uvs, pts = polyline(cam, base, top, 30)
        if len(uvs) >= 2:
            depth = np.mean(np.linalg.norm(pts - K_W, axis=1))
            thick = max(1, int(round(f_px * tower_width(scene, t) / depth)))
            L_t = scene.tower_albedo * E_sun * (0.5 if s is not None else 0) / np.pi + 0.1 * scene.sky_radiance_w_m2_sr_nm * band_nm
            cv2.polylines(img, [np.round(uvs).astype(np.int32)], False, float(L_t * e_per_L), thickness=thick)


def draw_receiver(img, plant, cam: CameraModel, T_W_R, s, scene: SceneModel, e_per_L: float,
                  E_sun: float) -> np.ndarray:
    """The receiver's body: the silhouette of the cylinder (convex hull of projected rim points), lit
    on its mirror side, and the coil's highlight; into ``img`` [e-] in place. Returns the body's
    mask (H, W) uint8."""
    H, W = cam.height, cam.width
    K_W = -cam.T_C_W[:3, :3].T @ cam.T_C_W[:3, 3]
    rc = plant.receiver
    rad, half_len = rc.diameter_m / 2, rc.length_m / 2
    phi = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    rim = np.concatenate([np.stack([rad * np.cos(phi), rad * np.sin(phi), np.full_like(phi, z)], -1)
                          for z in np.linspace(-half_len, half_len, 5)])
    rim_W = transform_points(T_W_R, rim)
    uv_rim, ok_rim = cam.project(rim_W)
    body_mask = np.zeros((H, W), np.uint8)
    if ok_rim.sum() >= 3:
        hull = cv2.convexHull(np.round(uv_rim[ok_rim]).astype(np.int32))
        cv2.fillConvexPoly(body_mask, hull, 1)
        L_body = (scene.receiver_reflectance * E_sun * scene.receiver_suns / np.pi) if s is not None else 0.0
        img[body_mask.astype(bool)] = L_body * e_per_L
        # The coil's highlight: the generator whose normal bisects the directions to the camera and
        # to the field's centre (where the concentrated light comes from), in the receiver's plane.
        if s is not None and L_body > 0:
            T_R_W = invert(T_W_R)
            k_R = transform_points(T_R_W, K_W)
            field_c = np.asarray(plant.mirror.curvature_center_m, float) * [1.0, 1.0, 0.0]
            m_R = transform_points(T_R_W, field_c)
            a, b = k_R[:2] / np.linalg.norm(k_R[:2]), m_R[:2] / max(np.linalg.norm(m_R[:2]), 1e-9)
            n = a + b
            if np.linalg.norm(n) > 1e-6:
                n = n / np.linalg.norm(n) * rad
                line = transform_points(T_W_R, np.array([[n[0], n[1], -0.8 * half_len], [n[0], n[1], 0.8 * half_len]]))
                uvl, _ = polyline(cam, line[0], line[1], 20)
                if len(uvl) >= 2:
                    cv2.polylines(img, [np.round(uvl).astype(np.int32)], False,
                                  float(L_body * scene.receiver_glint_gain * e_per_L), thickness=2)
    return body_mask


def draw_cables(img, plant, cam: CameraModel, T_W_R, s, scene: SceneModel, e_per_L: float, E_sun: float) -> None:
    """Each cable as a straight line from its exit point to its attachment, into ``img`` [e-] in place."""
    if not plant.cables:
        return
    att_W = transform_points(T_W_R, plant.attachment_points_m)
    ex_W = plant.exit_points_m
    L_c = scene.tower_albedo * E_sun * (0.6 if s is not None else 0) / np.pi
    for a_W, e_W in zip(att_W, ex_W):
        uvs, _ = polyline(cam, e_W, a_W, 60)
        if len(uvs) >= 2:
            cv2.polylines(img, [np.round(uvs * 16).astype(np.int32)], False, float(L_c * e_per_L), thickness=1,
                          shift=4)

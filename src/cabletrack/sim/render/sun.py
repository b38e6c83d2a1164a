"""The sun in a frame: its disk, its glints on the spherical mirror field, and the lens glare around it."""

from __future__ import annotations

import cv2
import numpy as np

from cabletrack.camera import CameraModel

from .models import SUN_ANGULAR_RADIUS_RAD, SUN_SOLID_ANGLE_SR, SceneModel, SensorModel


def draw_sun(img, cam: CameraModel, s, e_per_L: float, E_sun: float):
    """The sun's disk (at infinity, radiance E / Omega_sun) over ``img`` (H, W) [e-] when in view.

    Returns (img, sun_uv (2,) [px] or None, sun radius [px], electrons in the disk [e-]); ``img`` is
    a new array when the sun is drawn.
    """
    sun_uv, sun_r, sun_e_total = None, 0.0, 0.0
    if s is None:
        return img, sun_uv, sun_r, sun_e_total
    d_C = cam.T_C_W[:3, :3] @ s
    if d_C[2] > 0:
        uv, ok = cam.project_camera(d_C * 1e6)
        if ok and cam.in_image(uv, margin_px=-30):
            sun_uv = uv.reshape(2)
            sun_r = SUN_ANGULAR_RADIUS_RAD * float(cam.K[0, 0])
            L_sun = E_sun / SUN_SOLID_ANGLE_SR
            layer = np.zeros_like(img)
            cv2.circle(layer, (int(round(sun_uv[0] * 16)), int(round(sun_uv[1] * 16))), int(round(sun_r * 16)),
                       float(L_sun * e_per_L), thickness=-1, lineType=cv2.LINE_8, shift=4)
            sun_e_total = float(layer.sum())
            img = np.maximum(img, layer)
    return img, sun_uv, sun_r, sun_e_total


def mirror_glints(plant, cam: CameraModel, s, scene: SceneModel):
    """Specular points of the sun on the mirror field seen by the camera: a list of (point (3,) in W,
    angular tolerance [rad] (sun radius plus 3 sigma of the doubled slope error), the zone's sphere
    radius [m]). Found on a plan grid per zone, then refined by Newton steps in plan."""
    from cabletrack.optics import inward_normals, reflect, surface_points

    C = np.asarray(plant.mirror.curvature_center_m, float)
    K = -cam.T_C_W[:3, :3].T @ cam.T_C_W[:3, 3]
    out = []
    tol = SUN_ANGULAR_RADIUS_RAD + 3 * 2 * scene.facet_slope_error_rad
    for z in plant.mirror.zones:
        g = np.linspace(-z.outer_radius_m, z.outer_radius_m, 121)
        xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + C[:2]
        rp = np.hypot(*(xy - C[:2]).T)
        xy = xy[(rp >= z.inner_radius_m) & (rp < z.outer_radius_m)]

        def err(xy):
            p = surface_points(C, z.sphere_radius_m, xy)
            n = inward_normals(C, z.sphere_radius_m, p)
            r = reflect(-s, n)
            k = K - p
            k /= np.linalg.norm(k, axis=-1, keepdims=True)
            return np.arccos(np.clip(np.sum(r * k, -1), -1, 1)), p

        e, _ = err(xy)
        best = np.argsort(e)[:3]
        for i in best:
            x = xy[i].copy()
            for _ in range(20):  # gradient descent with a numeric gradient in plan
                h = 1e-3
                e0 = err(x[None])[0][0]
                gr = np.array([(err((x + [h, 0])[None])[0][0] - e0) / h, (err((x + [0, h])[None])[0][0] - e0) / h])
                if not np.all(np.isfinite(gr)) or np.linalg.norm(gr) < 1e-9:
                    break
                step = e0 / max(np.dot(gr, gr), 1e-12) * gr
                x = x - step
            e1, p1 = err(x[None])
            rr = np.hypot(*(x - C[:2]))
            if e1[0] < tol and z.inner_radius_m <= rr < z.outer_radius_m:
                if not any(np.linalg.norm(p1[0] - q) < 0.3 for q, _, _ in out):
                    out.append((p1[0], tol, z.sphere_radius_m))
    return out


def draw_mirror_glints(img, plant, cam: CameraModel, s, scene: SceneModel, e_per_L: float, E_sun: float) -> list:
    """Draw the sun's glints on the mirror field into ``img`` (H, W) [e-] in place; returns their
    image centres, a list of (2,) [px]."""
    glints = []
    if s is None or not scene.glints:
        return glints
    L_glint = scene.mirror_reflectance * E_sun / (np.pi * (SUN_ANGULAR_RADIUS_RAD + 2 * scene.facet_slope_error_rad) ** 2)
    C = np.asarray(plant.mirror.curvature_center_m, float)
    for p, tol, rho in mirror_glints(plant, cam, s, scene):
        uv, ok = cam.project(p[None], within_image=True)
        if not ok[0]:
            continue
        # The glint is the patch of mirror whose reflection of the sun reaches the camera: moving
        # by dx along a sphere of radius rho turns the reflected ray by 2 dx / rho, so the patch
        # has a radius tol * rho / 2 on the mirror. Its image is the projection of that disk
        # (conjugate semi-diameters from two tangent directions), foreshortened at grazing views.
        n = (C - p) / np.linalg.norm(C - p)
        t1 = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        r_p = 0.5 * tol * rho
        q, okq = cam.project(np.array([p + r_p * t1, p + r_p * t2]))
        if not okq.all():
            continue
        M = (q - uv[0]).T  # columns: image of the two tangent radii [px]
        U, sv, _ = np.linalg.svd(M)
        sv = np.minimum(sv, scene.glint_max_px)
        ang = float(np.degrees(np.arctan2(U[1, 0], U[0, 0])))
        cv2.ellipse(img, (int(round(uv[0, 0] * 16)), int(round(uv[0, 1] * 16))),
                    (max(int(round(sv[0] * 16)), 16), max(int(round(sv[1] * 16)), 16)), ang, 0, 360,
                    float(L_glint * e_per_L), thickness=-1, lineType=cv2.LINE_8, shift=4)
        glints.append(uv[0])
    return glints


def add_sun_glare(img, clutter_layer, sun_uv, sun_e_total: float, sensor: SensorModel) -> None:
    """The lens glare of the sun: a halo ``1 / (1 + (r / r0)^2)^(3/2)`` holding ``glare_fraction`` of
    the disk's electrons, added to ``img`` and ``clutter_layer`` (H, W) [e-] in place."""
    if sun_uv is None or not sun_e_total > 0:
        return
    H, W = img.shape
    r0 = sensor.glare_radius_px
    reach = int(min(max(H, W), 40 * r0))
    cx, cy = sun_uv
    x0, x1 = max(int(cx) - reach, 0), min(int(cx) + reach, W)
    y0, y1 = max(int(cy) - reach, 0), min(int(cy) + reach, H)
    if x1 > x0 and y1 > y0:
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / r0 ** 2
        glare = (sensor.glare_fraction * sun_e_total / (2 * np.pi * r0 ** 2)) / (1 + r2) ** 1.5
        img[y0:y1, x0:x1] += glare
        clutter_layer[y0:y1, x0:x1] += glare

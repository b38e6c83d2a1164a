"""The receiver's LEDs in a frame: which a camera sees (and what hides the others), their spots, and
the truth of each (clutter under the spot, saturation, signal-to-noise)."""

from __future__ import annotations

import numpy as np

from cabletrack.camera.visibility import emitter_visibility
from cabletrack.geometry import invert, transform_points

from .lines import segment_distance, tower_width
from .models import SceneModel, SensorModel
from .radiometry import led_flux_e
from .spots import add_spot


def led_visibility(plant, camera, T_W_R, *, scene: SceneModel | None = None) -> dict:
    """Where each LED projects and whether the camera sees it (geometry only, no image).

    camera: CameraModel with its pose. T_W_R: (4, 4) receiver pose.
    Returns a dict of arrays over the plant's LEDs: uv (n, 2) [px] (NaN where it does not project),
    projects (n,) bool, hidden_by (n,) str ('' when visible; see LedTruth), distance_m (n,) [m],
    emission_angle_rad (n,) [rad].
    """
    scene = scene or SceneModel()
    cam = camera
    K_W = -cam.T_C_W[:3, :3].T @ cam.T_C_W[:3, 3]
    rc = plant.receiver
    rad, half_len = rc.diameter_m / 2, rc.length_m / 2
    att_W = transform_points(T_W_R, plant.attachment_points_m) if plant.cables else np.zeros((0, 3))
    ex_W = plant.exit_points_m if plant.cables else np.zeros((0, 3))
    leds = plant.receiver.leds
    n = len(leds)
    p_R = plant.led_positions_m
    dirs_W = plant.led_directions @ T_W_R[:3, :3].T
    p_W = transform_points(T_W_R, p_R)
    uv, ok = cam.project(p_W)
    in_img = ok & cam.in_image(np.where(ok[:, None], uv, 0.0), margin_px=0.0)
    to_cam = K_W - p_W
    dist = np.linalg.norm(to_cam, axis=1)
    cos_e = np.sum(dirs_W * to_cam, 1) / dist
    emission = np.arccos(np.clip(cos_e, -1, 1))
    depth = (p_W @ cam.T_C_W[:3, :3].T + cam.T_C_W[:3, 3])[:, 2]
    hidden = np.full(n, "", dtype=object)
    hidden[~in_img] = "outside_image"
    hidden[depth <= 0] = "behind_camera"
    # The one visibility rule (cabletrack.camera.visibility) with the LED package's physical
    # emission, the half space in front of it: the beam pattern dims it toward 90 deg, the
    # detector decides.
    k_R = transform_points(invert(T_W_R), K_W)
    seen = emitter_visibility(k_R[None, :], p_R, plant.led_directions, 0.0, body_radius_m=rad,
                              body_half_length_m=half_len)
    hidden[(hidden == "") & ~seen.facing] = "facing_away"
    hidden[(hidden == "") & seen.occluded] = "receiver"
    if plant.cables:
        dc, _ = segment_distance(np.broadcast_to(K_W, (n, len(ex_W), 3)), np.broadcast_to(p_W[:, None], (n, len(ex_W), 3)),
                                  np.broadcast_to(ex_W, (n, len(ex_W), 3)), np.broadcast_to(att_W, (n, len(ex_W), 3)))
        r_c = plant.cable.diameter_m / 2 + 0.01
        for i in np.flatnonzero(hidden == ""):
            j = np.flatnonzero(dc[i] < r_c)
            if len(j):
                hidden[i] = f"cable:{plant.cables[j[0]].name}"
    for t in plant.towers:
        base = np.asarray(t.base_m, float)
        top = base + [0, 0, t.height_m]
        width = tower_width(scene, t)
        if np.linalg.norm((K_W - base)[:2]) < width:  # the camera's own tower
            continue
        dt, _ = segment_distance(np.broadcast_to(K_W, (n, 3)), p_W, np.broadcast_to(base, (n, 3)),
                                  np.broadcast_to(top, (n, 3)))
        for i in np.flatnonzero((hidden == "") & (dt < width / 2)):
            hidden[i] = f"tower:{t.name}"
    return {"uv": np.where(ok[:, None], uv, np.nan), "projects": ok, "hidden_by": hidden.astype(str),
            "distance_m": dist, "emission_angle_rad": emission}


def draw_leds(img, plant, cam, T_W_R, sensor: SensorModel, scene: SceneModel, focal_m: float):
    """Add the spot of every visible LED to ``img`` (H, W) [e-] in place.

    Returns (visibility dict of ``led_visibility``, visible (n,) bool, flux (n,) [e-], peak (n,) [e-]).
    """
    vis = led_visibility(plant, cam, T_W_R, scene=scene)
    n = len(vis["hidden_by"])
    uv, dist, emission = vis["uv"], vis["distance_m"], vis["emission_angle_rad"]
    visible = vis["hidden_by"] == ""
    flux = np.where(visible, led_flux_e(plant, sensor, scene, focal_m, dist, np.cos(emission)), 0.0)
    peak = np.zeros(n)
    for i in np.flatnonzero(visible):
        peak[i] = add_spot(img, uv[i, 0], uv[i, 1], flux[i], sensor.psf_sigma_px,
                           halo_fraction=sensor.halo_fraction, halo_sigma=sensor.halo_sigma_px)
    return vis, visible, flux, peak


def led_clutter(clutter_layer, uv, visible, flux, sensor: SensorModel, scene: SceneModel, body_mask,
                glints, sun_uv, sun_r: float, clutter_shift_px: float):
    """What lies under each visible LED's spot in the frame without LEDs (``clutter_layer`` (H, W) [e-]).

    Structure that would shift a windowed centroid (radius 4 sigma + 2 px) by more than
    ``clutter_shift_px``, or that a detector cannot tell apart (the sun), is named: 'sun',
    'receiver body', 'glint', 'sun smear' or 'structure'. Returns (clutter (n,) object, the
    background under each spot bg_e (n,) [e-], the centroid shift (n,) [px]).
    """
    H, W = clutter_layer.shape
    n = len(visible)
    clutter = np.full(n, "", dtype=object)
    bg_e = np.zeros(n)
    shift = np.zeros(n)
    r = int(np.ceil(4 * sensor.psf_sigma_px)) + 2
    for i in np.flatnonzero(visible):
        u, v = int(round(uv[i, 0])), int(round(uv[i, 1]))
        ya, yb, xa, xb = max(v - r, 0), min(v + r + 1, H), max(u - r, 0), min(u + r + 1, W)
        win = clutter_layer[ya:yb, xa:xb].astype(float)
        bg_e[i] = float(np.median(win))
        c = win - min(bg_e[i], float(np.median(np.concatenate([win[0], win[-1], win[:, 0], win[:, -1]]))))
        yy, xx = np.mgrid[ya:yb, xa:xb]
        shift[i] = np.hypot((c * (xx - uv[i, 0])).sum(), (c * (yy - uv[i, 1])).sum()) / max(flux[i], 1e-9)
        near_sun = sun_uv is not None and np.hypot(*(uv[i] - sun_uv)) < sun_r * 40
        if shift[i] > clutter_shift_px or near_sun or win.max() >= sensor.saturation_e:
            if near_sun:
                clutter[i] = "sun"
            elif body_mask[ya:yb, xa:xb].any():
                clutter[i] = "receiver body"
            elif any(np.hypot(*(uv[i] - g)) < scene.glint_max_px + r for g in glints):
                clutter[i] = "glint"
            elif sun_uv is not None and abs(uv[i, 0] - sun_uv[0]) < sun_r + r:
                clutter[i] = "sun smear"
            else:
                clutter[i] = "structure"
    return clutter, bg_e, shift


def led_signal(visible, peak, bg_e, clutter, sensor: SensorModel):
    """Saturated (n,), peak signal-to-noise snr (n,) [1] and well exposed (n,): visible, not saturated,
    no clutter and snr >= 20, of spots of peak (n,) [e-] over a background bg_e (n,) [e-]."""
    saturated = visible & (peak + bg_e >= sensor.saturation_e)
    g = sensor.electrons_per_dn
    pix_noise = np.sqrt(peak + bg_e + sensor.read_noise_e ** 2 + g * g / 12)
    snr = np.where(visible, peak / pix_noise, 0.0)
    well = visible & ~saturated & (clutter == "") & (snr >= 20)
    return saturated, snr, well

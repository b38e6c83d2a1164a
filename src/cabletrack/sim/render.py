"""Virtual NIR camera images of the plant, with the truth of every LED.

What one frame contains (in drawing order; radiometry in electrons per pixel, then the sensor):

- background: the clear sky (with a circumsolar aureole), the mirror field reflecting it, the ground;
  computed on a coarse grid of rays (every ``grid_px`` pixels) and interpolated;
- the sun's disk when it is in the field of view (radiance E / Omega_sun, far above full well);
- glints of the sun on the spherical mirror field (specular points found numerically, spread by the
  facets' slope errors) and along the receiver (the coil's highlight of the concentrated light);
- the towers (vertical bars), the receiver body (a cylinder lit by the concentrated flux on its
  mirror side) and the cables (lines from each exit point to its attachment), drawn over what lies
  behind them;
- the LEDs: point sources with a beam pattern ``I(theta) = I0 cos(theta)^m``, ``m = ln 0.5 / ln cos
  theta_half`` (the plant's ``half_angle_deg`` is the half-intensity angle), irradiance ``I / d^2`` on
  the aperture, imaged as a Gaussian core plus a wide scatter wing, integrated exactly over each
  pixel (differences of error functions), centred on the projection of the LED through the camera
  model (lens distortion included);
- the lens glare of the sun (a Lorentzian-like halo), charge overflow along the sun's columns
  (blooming) and readout smear over the whole columns;
- shot noise (Gaussian approximation of Poisson, exact in its first two moments), read noise,
  full-well clipping, a few hot pixels, black level and 8/12/16-bit quantisation.

Radiometry: a surface of radiance L [W m^-2 sr^-1] in the filter band gives each pixel
``L * A_ap * Omega_pix * T * QE * t / (h c / lambda)`` electrons, with ``A_ap * Omega_pix =
pi p^2 / (4 N^2)`` (p pixel pitch, N f-number): the camera equation, e.g. [1] ch. 4.
An LED of intensity I at distance d gives ``I * A_ap / d^2 * T * QE * t / (h c / lambda)``.
The LED is hidden (not drawn) by the one visibility rule (``cabletrack.camera.visibility``: facing
the camera, theta < 90 deg, the package's physical emission; the line of sight clear of the
receiver's own body, a finite cylinder; in front of the camera and inside the image) and by what
only the scene knows: a cable (within its radius plus 10 mm) or a tower. The truth also says when an LED
lies on clutter (the sun, its bloom or smear, a glint, the lit receiver body) that the detector
cannot separate it from.

Numbers that are assumptions (sensor, LED intensity, sky radiance, concentrations) are in
``SensorModel`` and ``SceneModel``, each with its reason.

References
----------
[1] G. C. Holst, "CCD Arrays, Cameras, and Displays", 2nd ed., SPIE Press / JCD Publishing, 1998.
[2] C. A. Gueymard, "The sun's total and spectral irradiance for solar energy applications and solar
    radiation models", Solar Energy 76(4), 423-453, 2004 (direct normal spectral irradiance near
    850 nm: about 0.9 W m^-2 nm^-1 for a clear sky at air mass 1.5).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.special import erf

from cabletrack.camera import CameraModel, camera_from_plant
from cabletrack.camera.visibility import emitter_visibility
from cabletrack.geometry import invert, transform_points

log = logging.getLogger(__name__)

_H, _C = 6.62607015e-34, 299792458.0
SUN_ANGULAR_RADIUS_RAD = 4.65e-3  # mean apparent radius of the solar disk (0.2666 deg)
SUN_SOLID_ANGLE_SR = np.pi * SUN_ANGULAR_RADIUS_RAD ** 2


@dataclass(frozen=True)
class SensorModel:
    """Camera sensor and lens radiometry (assumptions for a global-shutter NIR machine-vision camera).

    exposure_s: exposure time [s] (20 us: short enough that the LEDs at 15-30 m are well exposed in
        8 bit; the sun is saturated at any practical exposure).
    f_number: lens f-number [1]. wavelength_m: LED and filter centre, 850 nm [m].
    filter_bandwidth_m: band-pass filter FWHM [m]. filter_transmission: in band [1].
    quantum_efficiency: at 850 nm [1] (0.3, typical front-illuminated CMOS in the NIR).
    full_well_e: [e-]. read_noise_e: [e-]. black_level_dn: offset [DN]. bit_depth: 8, 12 or 16.
    gain: analog gain before the converter [1]; at 1 the full well maps to the largest code, above 1
        the converter saturates first (at max DN / gain of the full well).
    psf_sigma_px: Gaussian core of the lens PSF (diffraction at f/4 and 850 nm gives an Airy core
        of sigma ~0.42 lambda N = 1.4 um = 0.4 px; defocus and aberrations widen it) [px].
    halo_fraction, halo_sigma_px: share of an LED's light in a wide scatter wing, and its sigma.
    glare_fraction, glare_radius_px: share of the sun's energy scattered by the lens into a halo
        ``1 / (1 + (r / r0)^2)^(3/2)`` of scale r0 (bloom around the disk).
    spill_fraction: share of the charge above full well that escapes the anti-blooming drain and
        spills along the column (blooming) [1].
    smear_fraction: charge added to every pixel of a column per electron collected in it [1/px]
        (readout smear of the bright sun over the whole column).
    hot_pixels: number of hot pixels [1]; hot_pixel_dn: their excess [DN].
    """

    exposure_s: float = 20e-6
    f_number: float = 4.0
    wavelength_m: float = 850e-9
    filter_bandwidth_m: float = 50e-9
    filter_transmission: float = 0.9
    quantum_efficiency: float = 0.3
    full_well_e: float = 10000.0
    gain: float = 1.0
    read_noise_e: float = 10.0
    black_level_dn: float = 4.0
    bit_depth: int = 8
    psf_sigma_px: float = 0.9
    halo_fraction: float = 0.05
    halo_sigma_px: float = 3.0
    glare_fraction: float = 2e-3
    glare_radius_px: float = 12.0
    spill_fraction: float = 1e-3
    smear_fraction: float = 2.5e-6
    hot_pixels: int = 12
    hot_pixel_dn: float = 120.0

    @property
    def max_dn(self) -> int:
        return 2 ** self.bit_depth - 1

    @property
    def electrons_per_dn(self) -> float:
        """Conversion gain: at unit analog gain the full well maps to the largest code [e-/DN]."""
        return self.full_well_e / self.max_dn / self.gain

    @property
    def saturation_e(self) -> float:
        """Signal at which a pixel reads the largest code: full well or converter range [e-]."""
        return min(self.full_well_e, (self.max_dn - self.black_level_dn) * self.electrons_per_dn)


@dataclass(frozen=True)
class SceneModel:
    """Light sources and surfaces in the 850 nm band (assumptions with their reasons).

    led_intensity_w_sr: on-axis radiant intensity of one LED [W/sr] (high-power 850 nm emitters give
        about 0.5 to 1 W/sr at 1 A).
    sun_spectral_irradiance_w_m2_nm: direct normal spectral irradiance near 850 nm [W m^-2 nm^-1] ([2]).
    sky_radiance_w_m2_sr_nm: clear-sky spectral radiance away from the sun near 850 nm
        [W m^-2 sr^-1 nm^-1] (a few percent of the direct beam per steradian).
    aureole_gain, aureole_width_rad: the circumsolar sky is brighter by ``1 + g exp(-gamma / w)``.
    ground_albedo: in the NIR (dry soil, gravel) [1]. mirror_reflectance: silvered glass [1].
    facet_slope_error_rad: RMS slope error of the mirror facets (spreads the glints) [rad].
    glint_max_px: largest half-length drawn for a glint [px].
    receiver_reflectance: diffuse reflectance of the coil's black coating [1] (absorptance ~0.95).
    receiver_suns: mean concentration on the receiver's mirror-facing side [suns].
    receiver_glint_gain: radiance of the coil's specular highlight relative to the lit body [1].
    tower_width_m: width of a tower's silhouette [m]; None: 5 % of its height (a 20 m lattice tower
        about 1 m, a 1 m bench column 50 mm). tower_albedo: [1].
    """

    led_intensity_w_sr: float = 0.5
    sun_spectral_irradiance_w_m2_nm: float = 0.9
    sky_radiance_w_m2_sr_nm: float = 0.02
    aureole_gain: float = 10.0
    aureole_width_rad: float = 0.08
    ground_albedo: float = 0.25
    mirror_reflectance: float = 0.9
    facet_slope_error_rad: float = 2e-3
    glint_max_px: float = 60.0
    receiver_reflectance: float = 0.05
    receiver_suns: float = 20.0
    receiver_glint_gain: float = 20.0
    tower_width_m: float | None = None
    tower_albedo: float = 0.3
    glints: bool = True


@dataclass(frozen=True)
class LedTruth:
    """Per-LED truth of a rendered frame (arrays over the plant's LEDs, in the plant's order).

    ids: (n,) LED ids. uv: (n, 2) exact image positions [px] (NaN where the LED does not project).
    visible: (n,) drawn in the image. hidden_by: (n,) '' when visible, else 'receiver',
    'cable:<name>', 'tower:<name>', 'facing_away', 'behind_camera' or 'outside_image'.
    distance_m: (n,) [m]; emission_angle_rad: (n,) angle between the LED axis and the camera [rad];
    flux_e: (n,) electrons collected from the LED [e-]; peak_e: (n,) in its brightest pixel [e-];
    snr: (n,) peak signal over the noise of that pixel [1]; saturated: (n,) peak above full well;
    clutter: (n,) '' or what lies under the spot ('sun', 'glint', 'receiver body', 'sun smear',
    'structure' for cables and towers) when it would shift a windowed centroid by more than
    ``clutter_shift_px``; clutter_shift_px: (n,) that shift [px];
    well_exposed: (n,) visible, not saturated, no clutter and peak SNR >= 20.
    """

    ids: np.ndarray
    uv: np.ndarray
    visible: np.ndarray
    hidden_by: np.ndarray
    distance_m: np.ndarray
    emission_angle_rad: np.ndarray
    flux_e: np.ndarray
    peak_e: np.ndarray
    snr: np.ndarray
    saturated: np.ndarray
    clutter: np.ndarray
    clutter_shift_px: np.ndarray
    well_exposed: np.ndarray


@dataclass(frozen=True)
class RenderResult:
    """A rendered frame and its truth.

    image: (H, W) uint8 (8 bit) or uint16 (12/16 bit) [DN]. camera: the CameraModel used.
    T_W_R: (4, 4) receiver pose. sun_vector: (3,) or None. sun_uv: (2,) the sun's centre in the image
    [px] or None when it is not in view. sun_radius_px: [px]. glints_uv: (k, 2) glint centres [px].
    leds: LedTruth. sensor, scene: the models used. seed: the noise seed.
    """

    image: np.ndarray
    camera: CameraModel
    T_W_R: np.ndarray
    sun_vector: np.ndarray | None
    sun_uv: np.ndarray | None
    sun_radius_px: float
    glints_uv: np.ndarray
    leds: LedTruth
    sensor: SensorModel
    scene: SceneModel
    seed: int | None
    info: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------- helpers
def _electrons_per_radiance(sensor: SensorModel, pixel_size_m: float) -> float:
    """Electrons per pixel per unit in-band radiance [e- / (W m^-2 sr^-1)] (camera equation)."""
    a_omega = np.pi * pixel_size_m ** 2 / (4.0 * sensor.f_number ** 2)
    photon = _H * _C / sensor.wavelength_m
    return a_omega * sensor.filter_transmission * sensor.quantum_efficiency * sensor.exposure_s / photon


def _electrons_per_intensity(sensor: SensorModel, focal_length_m: float, distance_m) -> np.ndarray:
    """Electrons from a point source per unit intensity [e- / (W/sr)] at distance d [m]."""
    a_ap = np.pi * (focal_length_m / (2.0 * sensor.f_number)) ** 2
    photon = _H * _C / sensor.wavelength_m
    return (a_ap / np.asarray(distance_m) ** 2 * sensor.filter_transmission * sensor.quantum_efficiency
            * sensor.exposure_s / photon)


def _pixel_gauss(centre: float, start: int, n: int, sigma: float) -> np.ndarray:
    """Integral of a unit 1-D Gaussian over pixels start..start+n-1 (pixel k spans k-0.5..k+0.5)."""
    edges = np.arange(start, start + n + 1) - 0.5
    c = 0.5 * erf((edges - centre) / (np.sqrt(2.0) * sigma))
    return np.diff(c)


def add_spot(img: np.ndarray, u: float, v: float, flux: float, sigma: float, *, halo_fraction: float = 0.0,
             halo_sigma: float = 3.0) -> float:
    """Add a pixel-integrated Gaussian spot (plus optional wide wing) to ``img`` in place.

    img: (H, W) float array [e-]; (u, v): centre [px]; flux: total [e-]; sigma: core sigma [px].
    Returns the value added to the brightest pixel [e-].
    """
    H, W = img.shape
    reach = int(np.ceil(5 * max(sigma, halo_sigma if halo_fraction > 0 else sigma))) + 1
    x0, y0 = max(int(np.floor(u)) - reach, 0), max(int(np.floor(v)) - reach, 0)
    x1, y1 = min(int(np.floor(u)) + reach + 2, W), min(int(np.floor(v)) + reach + 2, H)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    nx, ny = x1 - x0, y1 - y0
    spot = (1 - halo_fraction) * np.outer(_pixel_gauss(v, y0, ny, sigma), _pixel_gauss(u, x0, nx, sigma))
    if halo_fraction > 0:
        spot += halo_fraction * np.outer(_pixel_gauss(v, y0, ny, halo_sigma), _pixel_gauss(u, x0, nx, halo_sigma))
    spot *= flux
    img[y0:y1, x0:x1] += spot.astype(img.dtype)
    return float(spot.max())


def _tower_width(scene: SceneModel, tower) -> float:
    return scene.tower_width_m if scene.tower_width_m is not None else 0.05 * tower.height_m


def _segment_distance(p0, p1, q0, q1):
    """Closest distance between segments p0-p1 (..., 3) and q0-q1 (..., 3), and the parameter on p."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.sum(d1 * d1, -1)
    e = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    b = np.sum(d1 * d2, -1)
    denom = a * e - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(denom > 1e-12, np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = (b * s + f) / e
        t = np.clip(t, 0, 1)
        s = np.clip((b * t - c) / a, 0, 1)
    cp = p0 + s[..., None] * d1
    cq = q0 + t[..., None] * d2
    return np.linalg.norm(cp - cq, axis=-1), s


def _polyline(cam: CameraModel, a_W, b_W, n: int = 40):
    """Image polyline (m, 2) of the straight segment a-b in W (only the part in front of the camera)."""
    t = np.linspace(0, 1, n)[:, None]
    pts = a_W[None] * (1 - t) + b_W[None] * t
    uv, valid = cam.project(pts)
    return uv[valid], pts[valid]


# ---------------------------------------------------------------------------------------------- poses
def receiver_pose(plant, sun_vector) -> tuple[np.ndarray, str]:
    """Target receiver pose T_W_R (4, 4) for a sun vector (3,), or the stow pose (axis vertical).

    Returns (T_W_R, reason): reason is '' when tracking, else why the receiver is stowed.
    """
    from cabletrack.optics import aim

    if sun_vector is not None:
        a = aim(plant, np.asarray(sun_vector, float)[None])
        if a.trackable[0]:
            return a.T_W_R[0], ""
        reason = str(a.reason[0])
    else:
        reason = "no sun"
    T = np.eye(4)
    T[:3, 3] = plant.receiver.stow_position_m
    return T, f"stowed: {reason}"


def sun_vector_at(plant, time) -> np.ndarray:
    """Sun vector (3,) in W at a time (ISO string, datetime or Timestamp; naive means UTC)."""
    import pandas as pd

    from cabletrack.sun import sun_vectors

    ts = pd.Timestamp(time)
    ts = ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")
    return sun_vectors(pd.DatetimeIndex([ts]), plant.site)[0]


# ---------------------------------------------------------------------------------------------- render
def _camera_of(plant, camera):
    if isinstance(camera, CameraModel):
        pc = next((c for c in plant.cameras if c.name == camera.name), None)
        return camera, pc
    if isinstance(camera, str):
        pc = plant.camera(camera)
        return camera_from_plant(pc), pc
    return camera_from_plant(camera), camera


def _background(cam: CameraModel, s, scene: SceneModel, grid_px: int, band_nm: float, field_xy=(0.0, 0.0),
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


def _mirror_glints(plant, cam: CameraModel, s, scene: SceneModel):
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
        dc, _ = _segment_distance(np.broadcast_to(K_W, (n, len(ex_W), 3)), np.broadcast_to(p_W[:, None], (n, len(ex_W), 3)),
                                  np.broadcast_to(ex_W, (n, len(ex_W), 3)), np.broadcast_to(att_W, (n, len(ex_W), 3)))
        r_c = plant.cable.diameter_m / 2 + 0.01
        for i in np.flatnonzero(hidden == ""):
            j = np.flatnonzero(dc[i] < r_c)
            if len(j):
                hidden[i] = f"cable:{plant.cables[j[0]].name}"
    for t in plant.towers:
        base = np.asarray(t.base_m, float)
        top = base + [0, 0, t.height_m]
        width = _tower_width(scene, t)
        if np.linalg.norm((K_W - base)[:2]) < width:  # the camera's own tower
            continue
        dt, _ = _segment_distance(np.broadcast_to(K_W, (n, 3)), p_W, np.broadcast_to(base, (n, 3)),
                                  np.broadcast_to(top, (n, 3)))
        for i in np.flatnonzero((hidden == "") & (dt < width / 2)):
            hidden[i] = f"tower:{t.name}"
    return {"uv": np.where(ok[:, None], uv, np.nan), "projects": ok, "hidden_by": hidden.astype(str),
            "distance_m": dist, "emission_angle_rad": emission}


def led_flux_e(plant, sensor: SensorModel, scene: SceneModel, focal_length_m: float, distance_m, cos_emission):
    """Electrons collected from each LED (n,) [e-]: beam pattern I0 cos^m, irradiance I / d^2 on the aperture.

    focal_length_m [m]; distance_m (n,) [m]; cos_emission (n,) cosine of the emission angle [1].
    """
    m_exp = np.array([np.log(0.5) / np.log(np.cos(np.radians(l.half_angle_deg))) if l.half_angle_deg < 90 else 0.0
                      for l in plant.receiver.leds])
    intensity = scene.led_intensity_w_sr * np.clip(cos_emission, 0, 1) ** m_exp
    return intensity * _electrons_per_intensity(sensor, focal_length_m, distance_m)


def _centred_peak_fraction(sensor: SensorModel) -> float:
    """Share of a spot's electrons in its pixel when centred on it (core plus wing) [1]."""
    core = (1 - sensor.halo_fraction) * erf(0.5 / (np.sqrt(2) * sensor.psf_sigma_px)) ** 2
    return float(core + sensor.halo_fraction * erf(0.5 / (np.sqrt(2) * sensor.halo_sigma_px)) ** 2)


def auto_exposure(plant, camera, T_W_R, *, sensor: SensorModel | None = None, scene: SceneModel | None = None,
                  target_fraction: float = 0.6, limits_s=(1e-7, 1e-3)) -> float:
    """Exposure time [s] that puts the brightest visible LED's peak at ``target_fraction`` of full well.

    camera: CameraModel or name; T_W_R: (4, 4). Clipped to ``limits_s``; the upper limit when no
    LED is visible. What a camera's auto-exposure on the LED spots would settle to.
    """
    sensor = sensor or SensorModel()
    scene = scene or SceneModel()
    cam, pc = _camera_of(plant, camera)
    pixel = pc.pixel_size_m if pc is not None else 3.45e-6
    focal = pc.focal_length_m if pc is not None else cam.K[0, 0] * pixel
    v = led_visibility(plant, cam, np.asarray(T_W_R, float), scene=scene)
    ok = v["hidden_by"] == ""
    if not ok.any():
        return float(sensor.exposure_s)
    one = replace(sensor, exposure_s=1.0)
    flux = led_flux_e(plant, one, scene, focal, v["distance_m"], np.cos(v["emission_angle_rad"]))[ok]
    core = _centred_peak_fraction(sensor)
    t = target_fraction * sensor.saturation_e / (core * flux.max())
    return float(np.clip(t, *limits_s))


def expected_peak_snr(sensor: SensorModel, flux_e, background_e: float = 50.0):
    """Peak signal-to-noise (n,) [1] of spots of flux (n,) [e-] centred on a pixel, over a background [e-]."""
    core = _centred_peak_fraction(sensor)
    peak = np.asarray(flux_e) * core
    g = sensor.electrons_per_dn
    return peak / np.sqrt(peak + background_e + sensor.read_noise_e ** 2 + g * g / 12)


def render_view(plant, camera, T_W_R, sun_vector=None, *, sensor: SensorModel | None = None,
                scene: SceneModel | None = None, seed: int | None = 0, grid_px: int = 16,
                noise: bool = True, clutter_shift_px: float = 0.02) -> RenderResult:
    """Render what one camera sees of the plant.

    Parameters
    ----------
    plant : cabletrack.plant.Plant
    camera : camera name (str), plant camera entry, or CameraModel (with its pose T_C_W)
    T_W_R : (4, 4) receiver pose in W [m]
    sun_vector : (3,) unit vector toward the sun in W, or None (night: no sun, dark sky)
    sensor, scene : the radiometric models (defaults: SensorModel(), SceneModel())
    seed : seed of the noise generator (None: fresh entropy)
    grid_px : spacing of the background's ray grid [px]
    noise : False renders the expected image (no shot, read noise, hot pixels), still quantised
    clutter_shift_px : an LED is marked as on clutter when the structure under its spot would shift
        a windowed centroid by more than this [px] (or when it lies in the sun's glare)

    Returns
    -------
    RenderResult with the image (uint8 for 8 bit, uint16 otherwise) and the truth of each LED.
    """
    sensor = sensor or SensorModel()
    scene = scene or SceneModel()
    if sensor.bit_depth not in (8, 10, 12, 14, 16):
        raise ValueError(f"sensor.bit_depth must be 8, 10, 12, 14 or 16, got {sensor.bit_depth}")
    for name in ("exposure_s", "gain", "full_well_e", "f_number", "psf_sigma_px"):
        v = getattr(sensor, name)
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"sensor.{name} must be a positive number, got {v!r}")
    T_W_R = np.asarray(T_W_R, float)
    if T_W_R.shape != (4, 4) or not np.all(np.isfinite(T_W_R)):
        raise ValueError(f"T_W_R must be a finite 4x4 pose, got shape {T_W_R.shape}")
    cam, pc = _camera_of(plant, camera)
    if sun_vector is not None:
        s = np.asarray(sun_vector, float).reshape(3)
        if abs(np.linalg.norm(s) - 1) > 1e-6:
            raise ValueError(f"sun_vector must be a unit vector, got {s.tolist()}")
        if s[2] <= -0.01:
            s = None  # below the horizon: no direct sun
    else:
        s = None
    pixel = pc.pixel_size_m if pc is not None else 3.45e-6
    focal = pc.focal_length_m if pc is not None else cam.K[0, 0] * pixel
    H, W = cam.height, cam.width
    f_px = float(cam.K[0, 0])
    band_nm = sensor.filter_bandwidth_m * 1e9
    e_per_L = _electrons_per_radiance(sensor, pixel)
    E_sun = scene.sun_spectral_irradiance_w_m2_nm * band_nm
    K_W = -cam.T_C_W[:3, :3].T @ cam.T_C_W[:3, 3]
    rng = np.random.default_rng(seed)

    img = (_background(cam, s, scene, grid_px, band_nm, plant.mirror.curvature_center_m[:2],
                       plant.mirror.outer_radius_m) * e_per_L).astype(np.float32)

    # Sun disk (at infinity).
    sun_uv, sun_r = None, 0.0
    sun_e_total = 0.0
    if s is not None:
        d_C = cam.T_C_W[:3, :3] @ s
        if d_C[2] > 0:
            uv, ok = cam.project_camera(d_C * 1e6)
            if ok and cam.in_image(uv, margin_px=-30):
                sun_uv = uv.reshape(2)
                sun_r = SUN_ANGULAR_RADIUS_RAD * f_px
                L_sun = E_sun / SUN_SOLID_ANGLE_SR
                layer = np.zeros_like(img)
                cv2.circle(layer, (int(round(sun_uv[0] * 16)), int(round(sun_uv[1] * 16))), int(round(sun_r * 16)),
                           float(L_sun * e_per_L), thickness=-1, lineType=cv2.LINE_8, shift=4)
                sun_e_total = float(layer.sum())
                img = np.maximum(img, layer)

    # Glints on the mirror field.
    glints = []
    if s is not None and scene.glints:
        L_glint = scene.mirror_reflectance * E_sun / (np.pi * (SUN_ANGULAR_RADIUS_RAD + 2 * scene.facet_slope_error_rad) ** 2)
        C = np.asarray(plant.mirror.curvature_center_m, float)
        for p, tol, rho in _mirror_glints(plant, cam, s, scene):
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

    # Towers.
    for t in plant.towers:
        base = np.asarray(t.base_m, float)
        top = base + [0, 0, t.height_m]
        uvs, pts = _polyline(cam, base, top, 30)
        if len(uvs) >= 2:
            depth = np.mean(np.linalg.norm(pts - K_W, axis=1))
            thick = max(1, int(round(f_px * _tower_width(scene, t) / depth)))
            L_t = scene.tower_albedo * E_sun * (0.5 if s is not None else 0) / np.pi + 0.1 * scene.sky_radiance_w_m2_sr_nm * band_nm
            cv2.polylines(img, [np.round(uvs).astype(np.int32)], False, float(L_t * e_per_L), thickness=thick)

    # Receiver body: the silhouette of the cylinder (convex hull of projected rim points).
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
                uvl, _ = _polyline(cam, line[0], line[1], 20)
                if len(uvl) >= 2:
                    cv2.polylines(img, [np.round(uvl).astype(np.int32)], False,
                                  float(L_body * scene.receiver_glint_gain * e_per_L), thickness=2)

    # Cables.
    att_W = transform_points(T_W_R, plant.attachment_points_m) if plant.cables else np.zeros((0, 3))
    ex_W = plant.exit_points_m if plant.cables else np.zeros((0, 3))
    if plant.cables:
        L_c = scene.tower_albedo * E_sun * (0.6 if s is not None else 0) / np.pi
        for a_W, e_W in zip(att_W, ex_W):
            uvs, _ = _polyline(cam, e_W, a_W, 60)
            if len(uvs) >= 2:
                cv2.polylines(img, [np.round(uvs * 16).astype(np.int32)], False, float(L_c * e_per_L), thickness=1,
                              shift=4)
    clutter_layer = img.copy()

    # LEDs.
    vis = led_visibility(plant, cam, T_W_R, scene=scene)
    n = len(vis["hidden_by"])
    uv, ok, hidden, dist, emission = vis["uv"], vis["projects"], vis["hidden_by"], vis["distance_m"], vis["emission_angle_rad"]
    visible = hidden == ""
    flux = np.where(visible, led_flux_e(plant, sensor, scene, focal, dist, np.cos(emission)), 0.0)
    peak = np.zeros(n)
    for i in np.flatnonzero(visible):
        peak[i] = add_spot(img, uv[i, 0], uv[i, 1], flux[i], sensor.psf_sigma_px,
                           halo_fraction=sensor.halo_fraction, halo_sigma=sensor.halo_sigma_px)

    # Lens glare of the sun, blooming and smear.
    if sun_uv is not None and sun_e_total > 0:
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
    over = np.maximum(img - sensor.full_well_e, 0)
    col_excess = over.sum(axis=0)
    if np.any(col_excess > 0):
        col_charge = img.sum(axis=0) * sensor.smear_fraction
        img += col_charge[None, :].astype(np.float32)
        clutter_layer += col_charge[None, :].astype(np.float32)
        spill_px = sensor.spill_fraction * col_excess / sensor.full_well_e / 2
        for j in np.flatnonzero(spill_px >= 0.5):
            rows = np.flatnonzero(img[:, j] >= sensor.full_well_e)
            a, b = rows.min(), rows.max()
            k = int(round(spill_px[j]))
            img[max(a - k, 0):a, j] = sensor.full_well_e
            img[b + 1:b + 1 + k, j] = sensor.full_well_e
            clutter_layer[max(a - k, 0):b + 1 + k, j] = sensor.full_well_e
    np.minimum(img, sensor.full_well_e, out=img)

    # Clutter under each visible LED spot: structure that would shift a windowed centroid (radius
    # 4 sigma + 2 px) by more than clutter_shift_px, or that a detector cannot tell apart (the sun).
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
    saturated = visible & (peak + bg_e >= sensor.saturation_e)
    g = sensor.electrons_per_dn
    pix_noise = np.sqrt(peak + bg_e + sensor.read_noise_e ** 2 + g * g / 12)
    snr = np.where(visible, peak / pix_noise, 0.0)
    well = visible & ~saturated & (clutter == "") & (snr >= 20)

    # Sensor.
    full = img >= np.float32(sensor.saturation_e)  # saturated pixels read the largest code
    if noise:
        img += np.sqrt(img) * rng.standard_normal(img.shape, dtype=np.float32)
        img += np.float32(sensor.read_noise_e) * rng.standard_normal(img.shape, dtype=np.float32)
    dn = img / np.float32(g) + np.float32(sensor.black_level_dn)
    if noise and sensor.hot_pixels:
        hy = rng.integers(0, H, sensor.hot_pixels)
        hx = rng.integers(0, W, sensor.hot_pixels)
        dn[hy, hx] += np.float32(sensor.hot_pixel_dn * (sensor.max_dn / 255))
    out = np.clip(np.rint(dn), 0, sensor.max_dn).astype(np.uint8 if sensor.bit_depth == 8 else np.uint16)
    out[full] = sensor.max_dn

    truth = LedTruth(ids=plant.led_ids, uv=uv, visible=visible, hidden_by=hidden, distance_m=dist, emission_angle_rad=emission, flux_e=flux,
                     peak_e=peak, snr=snr, saturated=saturated, clutter=clutter.astype(str),
                     clutter_shift_px=shift, well_exposed=well)
    return RenderResult(image=out, camera=cam, T_W_R=T_W_R, sun_vector=s, sun_uv=sun_uv, sun_radius_px=sun_r,
                        glints_uv=np.asarray(glints, float).reshape(-1, 2), leds=truth, sensor=sensor, scene=scene,
                        seed=seed, info={"electrons_per_radiance": e_per_L, "sun_electrons": sun_e_total})

"""The renderer's models and results: the sensor, the scene's light sources and surfaces, the truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cabletrack.camera import CameraModel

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

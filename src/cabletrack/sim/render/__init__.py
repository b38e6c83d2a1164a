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

The package, one job per module: ``models`` (SensorModel, SceneModel, the truth), ``poses`` (what a
view is rendered at), ``background`` (sky, mirror field, ground), ``sun`` (disk, glints, lens
glare), ``structure`` (towers, receiver body, cables), ``leds`` (visibility, spots, their truth),
``radiometry`` (camera equation, beam pattern), ``spots`` (pixel-integrated Gaussians),
``readout`` (blooming, smear, noise, quantisation), ``exposure`` (auto-exposure) and ``view``
(``render_view``: the order they are drawn in).

References
----------
[1] G. C. Holst, "CCD Arrays, Cameras, and Displays", 2nd ed., SPIE Press / JCD Publishing, 1998.
[2] C. A. Gueymard, "The sun's total and spectral irradiance for solar energy applications and solar
    radiation models", Solar Energy 76(4), 423-453, 2004 (direct normal spectral irradiance near
    850 nm: about 0.9 W m^-2 nm^-1 for a clear sky at air mass 1.5).
"""

from .exposure import auto_exposure
from .leds import led_visibility
from .models import SUN_ANGULAR_RADIUS_RAD, SUN_SOLID_ANGLE_SR, LedTruth, RenderResult, SceneModel, SensorModel
from .poses import receiver_pose, sun_vector_at
from .radiometry import expected_peak_snr, led_flux_e
from .spots import add_spot
from .view import render_view

__all__ = ["LedTruth", "RenderResult", "SUN_ANGULAR_RADIUS_RAD", "SUN_SOLID_ANGLE_SR", "SceneModel", "SensorModel",
           "add_spot", "auto_exposure", "expected_peak_snr", "led_flux_e", "led_visibility", "receiver_pose",
           "render_view", "sun_vector_at"]

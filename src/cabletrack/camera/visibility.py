"""Whether a camera sees an emitter on a body: the one LED-visibility rule of cabletrack.

An emitter (an LED, a beacon) at ``p`` with axis ``d`` is seen by a camera of centre ``c`` when

1. the camera lies within the emitter's cone: ``cos(angle(d, c - p)) >= cos_min``;
2. the sight line from ``p`` to ``c`` does not cross the body that carries the emitter (a solid
   cylinder, axis z of the body frame, end caps included: ``geometry.segment_hits_cylinder``);
3. the point projects: in front of the camera, inside its lens's valid field and inside the image
   (``CameraModel.project(..., within_image=True)``).

``emitter_visibility`` does 1 and 2 in the body's frame, where the emitters and the cylinder are
fixed; 3 is the camera model's own test. The rule lives here, below calibration, pose and sim, so
that the pose's prediction of which LEDs a camera should see, the simulated observations (fast
mode), the renderer (image mode) and the calibration's synthetic observations all use it.

The cone is the caller's, and the one place the modes differ, by their model of detection:
the renderer draws the physical emission of the LED package, the half space in front of its
mounting plane (``cos_min = 0``), and lets the beam pattern dim it and the detector decide; fast
mode, the pose's prediction and the calibration synthesis have no radiometry and take the LED's
half-intensity cone (``cos(half_angle)``, the plant's ``half_angle_deg``) as the part of its beam
in which it is reliably detected.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cabletrack.geometry.intersect import segment_hits_cylinder


class EmitterVisibility(NamedTuple):
    """facing (...,) bool: the camera is within the cone; occluded (...,) bool: the body hides the
    emitter (evaluated everywhere, also where not facing); visible: facing and not occluded."""

    facing: np.ndarray
    occluded: np.ndarray

    @property
    def visible(self) -> np.ndarray:
        return self.facing & ~self.occluded


def emitter_visibility(centres_B, points_B, directions_B, cos_min, *, body_radius_m: float = 0.0,
                       body_half_length_m: float = 0.0) -> EmitterVisibility:
    """Cone and body tests (rules 1 and 2 of the module) of emitters seen from camera centres.

    Parameters
    ----------
    centres_B : (..., 3) camera centres in the body frame B [m].
    points_B : (..., 3) emitter positions in B [m] (broadcast against ``centres_B``).
    directions_B : (..., 3) unit emitter axes in B (zero: an emitter seen from everywhere when
        ``cos_min <= 0``).
    cos_min : (...) cosine of the cone's half angle [1]; 0 for the half space in front.
    body_radius_m, body_half_length_m : the occluding cylinder (axis z_B, centred on B's origin)
        [m]; a zero radius for no body.

    Returns
    -------
    EmitterVisibility of the broadcast shape.
    """
    c = np.asarray(centres_B, float)
    p = np.asarray(points_B, float)
    to_cam = c - p
    dist = np.linalg.norm(to_cam, axis=-1)
    cosang = np.sum(to_cam * np.asarray(directions_B, float), axis=-1) / np.maximum(dist, 1e-12)
    facing = cosang >= np.asarray(cos_min, float)
    if body_radius_m > 0:
        c, p = np.broadcast_arrays(c, p)
        occluded = segment_hits_cylinder(p, c, body_radius_m, body_half_length_m)
    else:
        occluded = np.zeros(facing.shape, bool)
    return EmitterVisibility(facing, occluded)

"""The receiver's LED layout and one frame of blob observations, as the pose measurement sees them.

``LedLayout``: the LEDs (positions, emission directions and cones, ids) and the occluding body, in R.
The blobs of one frame are ``cabletrack.exchange.observations.Observations`` (the class the
observations files are read into); ``observations_from_images`` detects the blobs
of real (or rendered) frames with ``cabletrack.vision``. The rule of which LED a camera sees is in
``cabletrack.pose.visibility``; simulated observations are in ``cabletrack.sim.observations``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from cabletrack.exchange.observations import Observations
from cabletrack.exchange.targets import target_id


@dataclass
class LedLayout:
    """The receiver's LEDs and body, in R.

    positions_m (m, 3) [m], directions (m, 3) unit, half_angle_rad (m,) [rad], ids (m,) str, unique
    (integers given read as their decimal strings, ``cabletrack.exchange.targets.target_id``),
    body_radius_m and body_half_length_m: the cylinder (axis z_R, centred on the origin) that
    occludes [m]; zero radius for no occlusion. Observations name LEDs by id; the estimator works
    with their rows in this layout (``row_of``).
    """

    positions_m: np.ndarray
    directions: np.ndarray
    half_angle_rad: np.ndarray
    ids: np.ndarray
    body_radius_m: float = 0.0
    body_half_length_m: float = 0.0

    def __post_init__(self) -> None:
        self.ids = np.array([target_id(i, "LED id") for i in np.asarray(self.ids, dtype=object).reshape(-1)], dtype=str)
        if len(set(self.ids.tolist())) != len(self.ids):
            raise ValueError(f"LED ids must be unique, got {self.ids.tolist()}")

    def row_of(self, ids) -> np.ndarray:
        """Rows (k,) int in this layout of LED ids (k,) str; -1 for ``NO_ID`` (unknown), -2 for an id
        that is not in the layout."""
        index = self.__dict__.get("_index")
        if index is None:
            index = self.__dict__["_index"] = {i: k for k, i in enumerate(self.ids.tolist())}
        return np.array([-1 if i == "" else index.get(i, -2) for i in np.asarray(ids).astype(str).tolist()], dtype=int)

    @classmethod
    def from_plant(cls, plant) -> "LedLayout":
        leds = plant.receiver.leds
        return cls(positions_m=plant.led_positions_m, directions=plant.led_directions,
                   half_angle_rad=np.radians([l.half_angle_deg for l in leds]),
                   ids=plant.led_ids, body_radius_m=plant.receiver.diameter_m / 2,
                   body_half_length_m=plant.receiver.length_m / 2)


def as_layout(layout_or_plant) -> "LedLayout":
    """A ``LedLayout`` from itself or from a plant (``LedLayout.from_plant``)."""
    if isinstance(layout_or_plant, LedLayout):
        return layout_or_plant
    if hasattr(layout_or_plant, "receiver") and hasattr(layout_or_plant, "led_positions_m"):
        return LedLayout.from_plant(layout_or_plant)
    raise ValueError(f"expected a LedLayout or a Plant, got {type(layout_or_plant).__name__}")


def observations_from_images(cameras: Sequence, images: dict, *, time: str | None = None,
                             warnings: list | None = None, **detect_kwargs) -> Observations:
    """Image mode: detect LED blobs with ``cabletrack.vision.detect_leds`` in one frame per camera.

    ``images`` maps a camera name to a frame (H, W) uint8/uint16 array or an image file path.
    Unknown camera names raise ``ValueError``; so do unreadable files and frames of the wrong size.
    ``warnings``: a list that receives the detector's notes, as 'camera: note' (a bit depth inferred...).
    """
    from cabletrack.vision import detect_leds, load_frame

    by_name = {c.name: c for c in cameras}
    out = Observations(uv={}, sigma_px={}, time=time)
    for name, img in images.items():
        if name not in by_name:
            raise ValueError(f"unknown camera {name!r}; the cameras are {sorted(by_name)}")
        cam = by_name[name]
        if not isinstance(img, np.ndarray):
            img = load_frame(img)
        det = detect_leds(img, expected_shape=(cam.height, cam.width), **detect_kwargs)
        out.uv[name] = np.column_stack([np.asarray(det.x, float), np.asarray(det.y, float)]).reshape(-1, 2)
        out.sigma_px[name] = np.asarray(det.sigma_px, float).reshape(-1)
        if warnings is not None:
            warnings.extend(f"{name}: {note}" for note in det.info.warnings)
    return out

"""The plant description: a pydantic schema, validated when loaded.

Units are in the key names (`_m`, `_kg`, `_n`, `_pa`, `_deg`, `_c`, `_s`); every length is in
metres, every force in newtons. The schema describes; it computes nothing physical (DESIGN.md).
Frames: docs/conventions.md (world W: x east, y north, z up; receiver R: +z toward the sun end).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator, model_validator

from cabletrack.exchange.targets import target_id

Vec3 = tuple[float, float, float]


# Target and LED ids are strings (T01, led7); integers read as their decimal strings.
TargetId = Annotated[str, BeforeValidator(lambda v: target_id(v, "id"))]


class _Strict(BaseModel):
    """Unknown keys are errors: a typo (``mass_kgs``) or a wrong unit suffix is caught at once; so are
    inf and nan (TOML writes them ``inf``, ``nan``), which no physical quantity of a plant can be."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _finite(name: str, v: Vec3) -> Vec3:
    if not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name} must be finite numbers, got {list(v)}")
    return v


class Site(_Strict):
    latitude_deg: float = Field(ge=-90, le=90, description="Geodetic latitude, north positive. [deg]")
    longitude_deg: float = Field(ge=-180, le=180, description="Longitude, east positive. [deg]")
    altitude_m: float = Field(ge=-500, le=9000, description="Altitude above sea level. [m]")
    timezone: str = Field(description="IANA time zone of the site, for local times at the edges.")
    pressure_pa: float = Field(description="Typical air pressure, for refraction. [Pa]")
    temperature_c: float = Field(ge=-60, le=60, description="Typical air temperature. [degC]")
    design_wind_m_s: float = Field(gt=0, le=80, description="Wind above which the receiver stows. [m/s]")

    @field_validator("pressure_pa")
    @classmethod
    def _pressure_in_pascals(cls, v: float) -> float:
        if not 30_000 <= v <= 110_000:
            hint = " (that looks like hPa or mbar: multiply by 100)" if 300 <= v <= 1100 else ""
            raise ValueError(f"pressure_pa must be in pascals, 30000 to 110000, got {v}{hint}")
        return v

    @field_validator("timezone")
    @classmethod
    def _known_timezone(cls, v: str) -> str:
        from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

        try:
            ZoneInfo(v)
        except (ZoneInfoNotFoundError, ValueError):
            raise ValueError(f"timezone must be an IANA name such as 'Europe/Madrid', got {v!r}") from None
        return v


class MirrorZone(_Strict):
    """One zone of the field: an annulus (in plan) of a sphere centred on the common centre."""

    name: str
    inner_radius_m: float = Field(ge=0, description="Inner radius of the annulus, in plan. [m]")
    outer_radius_m: float = Field(gt=0, description="Outer radius of the annulus, in plan. [m]")
    sphere_radius_m: float = Field(gt=0, description="Radius of the zone's sphere. [m]")
    modules: int = Field(ge=1, description="Number of mirror modules in the zone.")

    @model_validator(mode="after")
    def _radii(self) -> "MirrorZone":
        if self.outer_radius_m <= self.inner_radius_m:
            raise ValueError(
                f"zone {self.name!r}: outer_radius_m ({self.outer_radius_m}) must exceed "
                f"inner_radius_m ({self.inner_radius_m})")
        if self.outer_radius_m >= self.sphere_radius_m:
            raise ValueError(
                f"zone {self.name!r}: outer_radius_m ({self.outer_radius_m}) must be smaller than "
                f"sphere_radius_m ({self.sphere_radius_m}), or the annulus is not on the sphere")
        return self


class MirrorField(_Strict):
    curvature_center_m: Vec3 = Field(description="Common centre of curvature C in W. [m]")
    zones: list[MirrorZone] = Field(min_length=1)

    _c = field_validator("curvature_center_m")(classmethod(lambda cls, v: _finite("curvature_center_m", v)))

    @model_validator(mode="after")
    def _zones_tile_the_field(self) -> "MirrorField":
        zones = sorted(self.zones, key=lambda z: z.inner_radius_m)
        if zones[0].inner_radius_m != 0:
            raise ValueError("the first zone (the cap) must start at inner_radius_m = 0")
        for a, b in zip(zones, zones[1:]):
            if abs(a.outer_radius_m - b.inner_radius_m) > 1e-9:
                raise ValueError(
                    f"zones {a.name!r} and {b.name!r} must meet: outer_radius_m {a.outer_radius_m} "
                    f"!= inner_radius_m {b.inner_radius_m}")
        for z in zones:
            bottom = self.curvature_center_m[2] - z.sphere_radius_m
            if bottom > self.curvature_center_m[2]:
                raise ValueError(f"zone {z.name!r} would lie above the centre of curvature")
        return self

    @property
    def outer_radius_m(self) -> float:
        return max(z.outer_radius_m for z in self.zones)

    @property
    def min_sphere_radius_m(self) -> float:
        return min(z.sphere_radius_m for z in self.zones)


class Aim(_Strict):
    """Where the receiver sits on the focal line, and when a sun position is worth tracking."""

    top_distance_m: float = Field(gt=0, description="Distance from C to the receiver's upper end, along -s. [m]")
    min_elevation_deg: float = Field(ge=0, lt=90, description="Lowest sun elevation tracked. [deg]")
    max_incidence_deg: float = Field(gt=0, le=60, description="Single-reflection limit of incidence. [deg]")
    min_useful_fraction: float = Field(
        gt=0, le=1, description="Least fraction of the field area within max_incidence_deg to track. [1]")


class Workspace(_Strict):
    """The box in W that the receiver's centre must stay in."""

    min_m: Vec3
    max_m: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> "Workspace":
        for i, axis in enumerate("xyz"):
            if self.max_m[i] <= self.min_m[i]:
                raise ValueError(f"workspace max_m[{i}] ({axis}) must exceed min_m[{i}]")
        return self

    def contains(self, p) -> np.ndarray:
        """Whether points (..., 3) [m] lie inside the box (elementwise)."""
        p = np.asarray(p, dtype=float)
        return np.all((p >= np.array(self.min_m)) & (p <= np.array(self.max_m)), axis=-1)


class TowerStructure(_Strict):
    """A tower's compliance: a vertical cantilever clamped at its base (EI and EA uniform over the
    height, the same in every horizontal direction: a tube or a square lattice), optionally held at
    its top by guy wires, lumped as one horizontal spring. A tower carries cables at several
    heights (mosaic-30m: 20 and 10 m), so its compliance is the cantilever's flexibility between
    those points, not one 3x3 stiffness at the top. Absent: the tower is rigid."""

    bending_stiffness_n_m2: float = Field(gt=0, description="E*I of the tower's section about a horizontal axis. [N m^2]")
    axial_stiffness_n: float = Field(gt=0, description="E*A of the tower's section. [N]")
    guy_stiffness_n_per_m: float = Field(
        default=0.0, ge=0, description="Horizontal stiffness of the guys at the tower's top, any direction; 0: free-standing. [N/m]")


class Tower(_Strict):
    name: str
    base_m: Vec3 = Field(description="Foot of the tower in W. [m]")
    height_m: float = Field(gt=0, le=100, description="Height of the tower. [m]")
    structure: TowerStructure | None = Field(
        default=None, description="The tower's compliance (a cantilever, optional guys); absent: rigid.")


class CableSpec(_Strict):
    """Properties shared by all cables (one steel wire rope type)."""

    diameter_m: float = Field(gt=0, le=0.2, description="Nominal rope diameter. [m]")
    linear_mass_kg_per_m: float = Field(gt=0, le=100, description="Mass per unstretched length. [kg/m]")
    ea_n: float = Field(gt=0, description="Axial stiffness E*A. [N]")
    tension_min_n: float = Field(gt=0, description="Least tension allowed (keeps sag bounded). [N]")
    tension_max_n: float = Field(gt=0, description="Largest tension allowed (safe working load). [N]")
    length_min_m: float = Field(gt=0, description="Shortest cable the winch can pay out to. [m]")
    length_max_m: float = Field(gt=0, description="Longest cable the drum holds. [m]")
    thermal_expansion_per_k: float = Field(default=1.2e-5, gt=0, lt=1e-4, description="Linear expansion. [1/K]")

    @model_validator(mode="after")
    def _bounds(self) -> "CableSpec":
        if self.tension_max_n <= self.tension_min_n:
            raise ValueError(f"tension_max_n ({self.tension_max_n}) must exceed tension_min_n ({self.tension_min_n})")
        if self.length_max_m <= self.length_min_m:
            raise ValueError(f"length_max_m ({self.length_max_m}) must exceed length_min_m ({self.length_min_m})")
        return self


class WinchSpec(_Strict):
    """The winches (one type). With ``turns_per_layer`` and ``layer_pitch_m`` the rope winds in layers
    (the effective radius grows by the pitch per layer); without them the drum is ideal (one radius)."""

    drum_radius_m: float = Field(gt=0, le=2, description="Drum radius (to the rope's centre, first layer). [m]")
    max_speed_m_s: float = Field(gt=0, description="Largest rope speed. [m/s]")
    max_accel_m_s2: float = Field(gt=0, description="Largest rope acceleration. [m/s^2]")
    turns_per_layer: int | None = Field(default=None, ge=1, le=10000, description="Turns of rope in one layer. [1]")
    layer_pitch_m: float | None = Field(
        default=None, gt=0, le=0.2, description="Radial rise of the rope's centre per layer (about 0.87 d nested, d stacked). [m]")
    dead_turns: float = Field(default=3.0, ge=0, le=100, description="Turns that stay on the drum at the longest cable. [1]")
    torsional_stiffness_n_m_per_rad: float | None = Field(
        default=None, gt=0, description="Torsional stiffness between the drum and its angle measurement (shaft, gearbox). [N m/rad]")

    @model_validator(mode="after")
    def _layering_pair(self) -> "WinchSpec":
        if (self.turns_per_layer is None) != (self.layer_pitch_m is None):
            raise ValueError("turns_per_layer and layer_pitch_m go together: give both (a layered drum) or neither "
                             "(an ideal drum)")
        return self


class Cable(_Strict):
    name: str
    tower: str = Field(description="Name of the tower the cable leaves from.")
    exit_m: Vec3 = Field(description="Cable exit point in W (centre of the pulley if it swivels). [m]")
    attachment_m: Vec3 = Field(description="Attachment point on the receiver, in R. [m]")
    pulley_radius_m: float = Field(default=0.0, ge=0, le=2, description="Swivelling pulley radius; 0 for a fixed eyelet. [m]")


class Hose(_Strict):
    """A heat-transfer hose: its pull on the receiver, modelled as a constant force."""

    name: str
    attachment_m: Vec3 = Field(description="Where it hangs on the receiver, in R. [m]")
    force_n: Vec3 = Field(description="Force the hose exerts on the receiver, in W. [N]")


class Led(_Strict):
    id: TargetId = Field(description="The LED's name (an integer reads as its decimal string).")
    position_m: Vec3 = Field(description="LED position in R. [m]")
    direction: Vec3 = Field(description="Emission axis (unit vector) in R.")
    half_angle_deg: float = Field(gt=0, le=90, description="Half-intensity half angle of the beam. [deg]")

    @field_validator("direction")
    @classmethod
    def _unit(cls, v: Vec3) -> Vec3:
        n = math.sqrt(sum(x * x for x in v))
        if not 0.99 < n < 1.01:
            raise ValueError(f"direction must be a unit vector, got {list(v)} (norm {n:.3f})")
        return tuple(x / n for x in v)


class Receiver(_Strict):
    length_m: float = Field(gt=0, le=20, description="Length along +z. [m]")
    diameter_m: float = Field(gt=0, le=10, description="Outer diameter. [m]")
    mass_kg: float = Field(gt=0, description="Mass, with fluid, crossbars and LEDs. [kg]")
    center_of_mass_m: Vec3 = Field(description="Centre of mass in R. [m]")
    drag_coefficient: float = Field(gt=0, le=3, description="Drag coefficient of the cylinder across the wind. [1]")
    hoses: list[Hose] = Field(default_factory=list)
    leds: list[Led] = Field(min_length=4)
    stow_position_m: Vec3 = Field(description="Where the receiver's centre parks (sunset, high wind), in W. [m]")

    @model_validator(mode="after")
    def _unique_leds(self) -> "Receiver":
        ids = [l.id for l in self.leds]
        if len(set(ids)) != len(ids):
            raise ValueError(f"LED ids must be unique, got {ids}")
        return self


class Camera(_Strict):
    """One camera of the network. The pose is given by where it stands and what it looks at."""

    name: str
    model: Literal["pinhole", "fisheye", "omnidir"]
    image_width: int = Field(gt=0, le=20000)
    image_height: int = Field(gt=0, le=20000)
    pixel_size_m: float = Field(gt=0, lt=1e-4, description="Pixel pitch. [m]")
    focal_length_m: float = Field(gt=0, lt=0.5, description="Lens focal length. [m]")
    principal_point_px: tuple[float, float] | None = Field(
        default=None, description="(cx, cy); default the image centre. [px]")
    distortion_coefficients: list[float] = Field(
        default_factory=list, description="The model's own coefficients, OpenCV order (k1 k2 p1 p2 k3 ... or k1..k4).")
    position_m: Vec3 = Field(description="Projection centre in W. [m]")
    look_at_m: Vec3 = Field(description="A point in W on the optical axis. [m]")
    up: Vec3 = Field(default=(0.0, 0.0, 1.0), description="World direction that appears up in the image.")

    @model_validator(mode="after")
    def _checks(self) -> "Camera":
        n = len(self.distortion_coefficients)
        allowed = {"pinhole": (0, 4, 5, 8), "fisheye": (0, 4), "omnidir": tuple(range(0, 9))}[self.model]
        if n not in allowed:
            raise ValueError(f"camera {self.name!r}: model {self.model!r} takes {allowed} distortion "
                             f"coefficients, got {n}")
        d = np.subtract(self.look_at_m, self.position_m)
        if np.linalg.norm(d) < 1e-6:
            raise ValueError(f"camera {self.name!r}: look_at_m equals position_m")
        if np.linalg.norm(np.cross(d, self.up)) < 1e-6 * np.linalg.norm(d):
            raise ValueError(f"camera {self.name!r}: the optical axis is parallel to 'up'; give another 'up'")
        return self

    @property
    def fx_px(self) -> float:
        return self.focal_length_m / self.pixel_size_m

    @property
    def camera_matrix(self) -> np.ndarray:
        """3x3 intrinsic matrix K (square pixels). [px]"""
        cx, cy = self.principal_point_px or ((self.image_width - 1) / 2, (self.image_height - 1) / 2)
        f = self.fx_px
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    @property
    def T_C_W(self) -> np.ndarray:
        """World-to-camera transform (4x4) from position, look-at point and up (OpenCV axes)."""
        z = np.subtract(self.look_at_m, self.position_m)
        z = z / np.linalg.norm(z)
        x = np.cross(z, np.asarray(self.up, dtype=float))  # image x to the right, y down (OpenCV)
        x = x / np.linalg.norm(x)
        y = np.cross(z, x)
        R_C_W = np.vstack([x, y, z])
        T = np.eye(4)
        T[:3, :3] = R_C_W
        T[:3, 3] = -R_C_W @ np.asarray(self.position_m, dtype=float)
        return T


class ReferenceTarget(_Strict):
    id: TargetId = Field(description="The target's name (an integer reads as its decimal string).")
    position_m: Vec3 = Field(description="Surveyed position in W. [m]")
    sigma_m: float = Field(default=0.001, gt=0, description="Survey standard deviation per axis. [m]")


class Controller(_Strict):
    step_s: float = Field(gt=0, le=60, description="Control period. [s]")
    kp: float = Field(ge=0, le=10, description="Proportional gain on the measured pose error. [1]")
    ki_per_s: float = Field(ge=0, le=10, description="Integral gain. [1/s]")
    max_correction_m: float = Field(gt=0, description="Anti-windup bound on the position correction. [m]")
    max_correction_rad: float = Field(gt=0, description="Anti-windup bound on the axis correction. [rad]")
    gate_position_m: float = Field(gt=0, description="A measurement further than this from the prediction is rejected. [m]")
    max_measurement_sigma_m: float = Field(gt=0, description="A measurement with a larger position sigma is not used. [m]")
    position_tolerance_m: float = Field(gt=0, description="Positioning requirement. [m]")
    measurement_tolerance_m: float = Field(gt=0, description="Measurement uncertainty requirement. [m]")


class Plant(_Strict):
    name: str
    description: str = ""
    facts: dict[str, str] = Field(default_factory=dict, description="Keys that are public facts, with their source.")
    assumptions: dict[str, str] = Field(default_factory=dict, description="Keys that are assumptions, with the reason.")
    site: Site
    mirror: MirrorField
    aim: Aim
    workspace: Workspace
    towers: list[Tower] = Field(default_factory=list, description="Towers (or frame columns) that carry cables and cameras.")
    cable: CableSpec | None = Field(default=None, description="Rope type; required when there are cables.")
    winch: WinchSpec | None = Field(default=None, description="Winch type; required when there are cables.")
    cables: list[Cable] = Field(default_factory=list, description="None for a bench without a robot, else 6 or more.")
    receiver: Receiver
    reference_targets: list["ReferenceTarget"] = Field(
        default_factory=list, description="Targets in W measured by an external system (datum of the camera network).")
    cameras: list[Camera] = Field(default_factory=list)
    controller: Controller

    @model_validator(mode="after")
    def _cross_checks(self) -> "Plant":
        towers = {t.name for t in self.towers}
        if self.cables and (self.cable is None or self.winch is None):
            raise ValueError("a plant with cables needs the [cable] and [winch] tables")
        if 0 < len(self.cables) < 6:
            raise ValueError(f"a cable robot needs at least 6 cables to hold 6 degrees of freedom, got {len(self.cables)}")
        for c in self.cables:
            if c.tower not in towers:
                raise ValueError(f"cable {c.name!r}: tower {c.tower!r} is not one of {sorted(towers)}")
        for kind, names in (("cable", [c.name for c in self.cables]), ("camera", [c.name for c in self.cameras]),
                            ("tower", [t.name for t in self.towers])):
            if len(set(names)) != len(names):
                raise ValueError(f"{kind} names must be unique, got {names}")
        self._check_cables_reach()
        self._check_documented_keys()
        return self

    def _check_cables_reach(self) -> None:
        """Every cable must span its exit to the receiver's stow pose within its length range.

        A plain distance check (axis vertical, no spin): a cable that cannot even reach the stow
        pose is a wrong number in the file, not a physics question.
        """
        if not self.cables:
            return
        stow = np.asarray(self.receiver.stow_position_m)
        lo, hi = self.cable.length_min_m, self.cable.length_max_m
        for c in self.cables:
            d = float(np.linalg.norm(np.subtract(c.exit_m, stow + np.asarray(c.attachment_m))))
            if not lo <= d <= hi:
                raise ValueError(
                    f"cable {c.name!r} cannot reach the stow pose: it would be {d:.2f} m long, outside "
                    f"the cable length range [{lo}, {hi}] m (check exit_m {list(c.exit_m)} and "
                    f"receiver.stow_position_m {list(stow)})")

    def _check_documented_keys(self) -> None:
        data = self.model_dump()
        for table in ("facts", "assumptions"):
            for key in getattr(self, table):
                node = data
                for part in key.split("."):
                    if isinstance(node, dict) and part in node:
                        node = node[part]
                    elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
                        node = node[int(part)]
                    else:
                        raise ValueError(f"{table} names the key {key!r}, which is not in the plant")

    # Convenience views, arrays in SI units (descriptions, not physics).
    @property
    def exit_points_m(self) -> np.ndarray:
        """(n_cables, 3) cable exit points in W. [m]"""
        return np.array([c.exit_m for c in self.cables], dtype=float)

    @property
    def attachment_points_m(self) -> np.ndarray:
        """(n_cables, 3) attachment points in R. [m]"""
        return np.array([c.attachment_m for c in self.cables], dtype=float)

    @property
    def led_positions_m(self) -> np.ndarray:
        """(n_leds, 3) LED positions in R. [m]"""
        return np.array([l.position_m for l in self.receiver.leds], dtype=float)

    @property
    def led_directions(self) -> np.ndarray:
        """(n_leds, 3) LED emission axes in R (unit)."""
        return np.array([l.direction for l in self.receiver.leds], dtype=float)

    @property
    def led_ids(self) -> np.ndarray:
        """(n_leds,) str LED ids."""
        return np.array([l.id for l in self.receiver.leds], dtype=str)

    @property
    def has_cable_robot(self) -> bool:
        return bool(self.cables)

    def camera(self, name: str) -> Camera:
        for c in self.cameras:
            if c.name == name:
                return c
        raise ValueError(f"unknown camera {name!r}; the plant {self.name!r} has {[c.name for c in self.cameras]}")

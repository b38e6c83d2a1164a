"""Faults injected into a day of the twin: what breaks, when, and for how long.

Kinds: ``camera-lost`` (a camera gives no blobs), ``gust`` (the wind speed is raised to ``speed_m_s``,
above the design wind: the controller must stow), ``led-dead`` (an LED stops emitting for the rest of
the run, ``duration_s`` = inf), ``bad-measurements`` (the pose solver returns confident but wrong poses:
offset by ``offset_m`` in a random direction, with a small reported covariance, so that only the
controller's gate can catch them). Times ``start_s`` are seconds from the run's first step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cabletrack.exchange.targets import target_id

KINDS = ("camera-lost", "gust", "led-dead", "bad-measurements")


@dataclass(frozen=True)
class Fault:
    """kind: one of KINDS; start_s [s from the run's start]; duration_s [s] (inf: to the end);
    camera: camera name (camera-lost); led_id (led-dead; str, an int reads as its string); speed_m_s (gust) [m/s]; offset_m (bad) [m]."""

    kind: str
    start_s: float
    duration_s: float
    camera: str = ""
    led_id: str = ""
    speed_m_s: float = 0.0
    offset_m: float = 0.5

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"fault kind must be one of {KINDS}, got {self.kind!r}")
        if not self.duration_s > 0:
            raise ValueError(f"fault duration_s must be > 0, got {self.duration_s}")
        if self.led_id != "":
            object.__setattr__(self, "led_id", target_id(self.led_id, "fault led_id"))

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s

    def describe(self) -> str:
        dur = "for the rest of the run" if not np.isfinite(self.duration_s) else f"for {self.duration_s:.0f} s"
        what = {"camera-lost": f"camera {self.camera} lost",
                "gust": f"gust of {self.speed_m_s:.0f} m/s",
                "led-dead": f"LED {self.led_id} dead",
                "bad-measurements": f"burst of wrong poses ({self.offset_m * 1e3:.0f} mm off, confident)"}[self.kind]
        return f"{what} {dur}"


@dataclass
class FaultState:
    """The faults in force at one instant: lost camera names, dead LED ids, gust speed (None: none),
    whether measurements are corrupted (and by how much)."""

    lost_cameras: set = field(default_factory=set)
    dead_leds: set = field(default_factory=set)
    gust_m_s: float | None = None
    bad_offset_m: float = 0.0


def state_at(faults, t_s: float) -> FaultState:
    """The combined FaultState of a list of faults at t_s [s]."""
    st = FaultState()
    for f in faults or ():
        if not f.active(t_s):
            continue
        if f.kind == "camera-lost":
            st.lost_cameras.add(f.camera)
        elif f.kind == "led-dead":
            st.dead_leds.add(f.led_id)
        elif f.kind == "gust":
            st.gust_m_s = max(st.gust_m_s or 0.0, f.speed_m_s)
        else:
            st.bad_offset_m = max(st.bad_offset_m, f.offset_m)
    return st


def default_faults(plant, track_start_s: float, track_end_s: float) -> list[Fault]:
    """One fault of each kind, spread over the tracking window [track_start_s, track_end_s] [s]:
    a camera lost for 10 min at 20 %, a bad-measurement burst of 1 min at 35 %, an LED that dies at
    50 %, a 2 min gust at 1.4 x the design wind at 70 %."""
    span = track_end_s - track_start_s
    if span <= 0:
        raise ValueError(f"the tracking window must have a positive length, got {span} s")
    at = lambda f: track_start_s + f * span  # noqa: E731
    cam = plant.cameras[0].name if plant.cameras else ""
    return [
        Fault("camera-lost", at(0.20), 600.0, camera=cam),
        Fault("bad-measurements", at(0.35), 60.0, offset_m=0.5),
        Fault("led-dead", at(0.50), float("inf"), led_id=str(plant.led_ids[0])),
        Fault("gust", at(0.70), 120.0, speed_m_s=1.4 * plant.site.design_wind_m_s),
    ]

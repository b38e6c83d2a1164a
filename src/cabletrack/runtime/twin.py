"""The twin backends: the digital twin (``cabletrack.sim``) behind the runtime's interfaces.

One :class:`TwinWorld` holds the true plant (``sim.twin.TruePlant``, seeded errors), its weather and
the receiver's true pose; three thin views of it implement the interfaces of
``runtime.backends``:

- :class:`TwinFrames` (``FrameSource``): every camera's frame at the frame rate, fast mode: the
  LEDs projected through the TRUE cameras from the true pose at the frame's time, with centroid
  noise, occlusion and spurious blobs (``sim.observations.simulate_observations``, as
  ``sim.sensor``'s fast mode); a camera can be silenced over a time window (a fault);
- :class:`TwinDrives` (``Drives``): the true plant's winches: a set of length set-points is reached
  within the control period (quasi-static, as ``sim.runner``: the loop is much slower than the
  cables' dynamics), each drum's step clamped to the winch's speed limit over the time since the
  last command (the controller already limits speed and acceleration; this is the drive's own
  guard); the receiver settles where the true plant's forward kinematics puts it under the true
  loads and the wind; drum angles (commanded length / nominal drum radius, what the encoders read)
  and load-cell tensions (1 % + 20 N noise, as the runner's) come back;
- :class:`TwinWeather` (``Weather``): the twin's wind at the anemometer.

The world draws its randomness as ``sim.runner.run_day`` does (one seed, spawned in the same order:
twin, wind, sensor, misc) and samples the wind and the cable temperature on the same control-period
grid, so a twin run and ``simulate`` over the same window and seed share the true plant and the wind.
The runtime never imports this module: ``cli.run`` builds the backends and hands them over.
"""

from __future__ import annotations

import datetime as _dt
import math
from typing import Iterator, Sequence

import numpy as np
import pandas as pd

from cabletrack.control.safety import stow_pose
from cabletrack.sim.observations import simulate_observations
from cabletrack.sim.twin import TwinErrors, WindSpec, twin_world

from .backends import Blobs, DriveFeedback, Frame, WindReading

__all__ = ["TwinWorld", "TwinFrames", "TwinDrives", "TwinWeather", "twin_backends"]


def _utc(t) -> _dt.datetime:
    return pd.Timestamp(t).tz_convert("UTC").to_pydatetime()


class TwinWorld:
    """The twin's world over a run window.

    plant: nominal Plant; start, end: timezone-aware; step_s: the control period, the grid of the wind
    and temperature samples [s]; seed: one seed (``run_day``'s order); errors, wind: the twin's error
    sizes and wind; kinematics: 'catenary' | 'straight'; noise_px: centroid noise [px]; spurious:
    mean spurious blobs per camera and frame.

    Attributes: true (TruePlant), T_W_R (4, 4) the receiver's true pose now, cameras_true (the true
    camera models, the plant's order), layout (LedLayout).
    """

    def __init__(self, plant, start, end, step_s: float, *, seed: int = 0, errors: TwinErrors = TwinErrors(),
                 wind: WindSpec = WindSpec(), kinematics: str = "catenary", noise_px: float = 0.2,
                 spurious: float = 0.5):
        from cabletrack.camera import cameras_from_plant
        from cabletrack.pose import LedLayout

        if not plant.has_cable_robot:
            raise ValueError(f"plant {plant.name!r} has no cable robot for the twin to move")
        self.plant, self.step_s = plant, float(step_s)
        self.start, self.end = _utc(start), _utc(end)
        n = int((self.end - self.start).total_seconds() // self.step_s) + 1
        self.grid = pd.date_range(pd.Timestamp(self.start), periods=n, freq=pd.Timedelta(seconds=self.step_s))
        w = twin_world(plant, self.grid, seed, errors=errors, wind=wind, kinematics=kinematics)
        self.true, self.wind_W, self.temperature_c = w.true, w.wind_W, w.temperature_c
        self.rng_sensor, self.rng_misc = w.rng_sensor, w.rng_misc
        self.T_W_R = stow_pose(plant)
        self.cameras_true = [c.with_pose(T) for c, T in zip(cameras_from_plant(plant), self.true.camera_T_C_W)]
        self.layout = LedLayout.from_plant(plant)
        self.noise_px, self.spurious = float(noise_px), float(spurious)

    def _k(self, t: _dt.datetime) -> int:
        """The grid sample in force at t (the latest at or before it; the first before the start)."""
        k = int(math.floor((t - self.start).total_seconds() / self.step_s + 1e-9))
        return min(max(k, 0), len(self.grid) - 1)

    def wind_at(self, t: _dt.datetime) -> np.ndarray:
        """Wind velocity (3,) in W at t [m/s]."""
        return self.wind_W[self._k(t)]

    def temperature_at(self, t: _dt.datetime) -> float:
        """Cable temperature at t [degC]."""
        return float(self.temperature_c[self._k(t)])

    def truth(self) -> np.ndarray:
        """The receiver's true pose T_W_R (4, 4) now (a copy)."""
        return self.T_W_R.copy()


class TwinFrames:
    """The cameras of the twin (``FrameSource``), fast mode: one frame per camera and trigger at
    ``frame_rate_hz`` from the world's start to its end, frame ids from 0, exposure ``exposure_s``.
    Frames are made when they are asked for (a generator), so each sees the true pose at that
    moment. ``silence(camera, start, end)``: the camera sends nothing in [start, end) (a fault)."""

    def __init__(self, world: TwinWorld, cameras: Sequence[str], frame_rate_hz: float, *, exposure_s: float = 1e-3):
        names = [c.name for c in world.cameras_true]
        unknown = [c for c in cameras if c not in names]
        if unknown:
            raise ValueError(f"twin frames: unknown camera(s) {unknown}; the plant has {names}")
        if not frame_rate_hz > 0:
            raise ValueError(f"frame_rate_hz must be > 0, got {frame_rate_hz!r}")
        self.world, self.cameras = world, tuple(cameras)
        self._models = [world.cameras_true[names.index(c)] for c in self.cameras]
        self.period = _dt.timedelta(seconds=1.0 / frame_rate_hz)
        self.exposure_s = float(exposure_s)
        self._silent: list[tuple[str, _dt.datetime, _dt.datetime]] = []
        self._closed = False

    def silence(self, camera: str, start: _dt.datetime, end: _dt.datetime) -> None:
        if camera not in self.cameras:
            raise ValueError(f"no camera {camera!r} among {list(self.cameras)}")
        self._silent.append((camera, start, end))

    def frames(self) -> Iterator[Frame]:
        w, k = self.world, 0
        while not self._closed:
            t = w.start + k * self.period
            if t > w.end:
                return
            obs = simulate_observations(self._models, w.layout, w.T_W_R, w.rng_sensor, noise_px=w.noise_px,
                                        spurious=w.spurious)
            for name in self.cameras:
                if any(c == name and a <= t < b for c, a, b in self._silent):
                    continue
                uv = np.asarray(obs.uv[name], float).reshape(-1, 2)
                # the detector does not know its noise: NaN, the pose stage assumes its own sigma
                yield Frame(name, k, t, self.exposure_s, blobs=Blobs(uv, np.full(len(uv), np.nan)))
            k += 1

    def close(self) -> None:
        self._closed = True


class TwinDrives:
    """The true plant's winches (``Drives``): see the module docstring. clock: the run's clock (the
    drives measure continuously: feedback is stamped with its time)."""

    def __init__(self, world: TwinWorld, clock):
        self.world, self.clock = world, clock
        self.cables = tuple(c.name for c in world.plant.cables)
        self.v_max = world.plant.winch.max_speed_m_s
        self.r_drum = world.plant.winch.drum_radius_m
        self._lengths: np.ndarray | None = None
        self._time: _dt.datetime | None = None
        self._tensions: np.ndarray | None = None
        self.fault = ""
        self.fk_failures = 0

    def command(self, time: _dt.datetime, lengths_m: np.ndarray) -> None:
        L = np.asarray(lengths_m, dtype=float)
        if L.shape != (len(self.cables),) or not np.all(np.isfinite(L)):
            self.fault = f"set-points must be {len(self.cables)} finite lengths [m], got shape {L.shape}"
            return
        if self._lengths is not None:
            # the drive's own guard; the inner tension loop's re-commands at the same time are small
            dt = max((time - self._time).total_seconds(), 0.0)
            step = L - self._lengths
            cap = self.v_max * max(dt, 0.1)
            L = self._lengths + np.clip(step, -cap, cap)
        w = self.world
        wind = w.wind_at(time)
        res, fki, _ = w.true.settle(L, w.temperature_at(time), wind, w.T_W_R, T_fallback=w.T_W_R)
        if fki.balanced:
            w.T_W_R = np.asarray(res.T_W_R, dtype=float)
            t = np.asarray(res.tensions, dtype=float)
            rng = w.rng_misc
            self._tensions = t * (1 + 0.01 * rng.standard_normal(len(t))) + 20 * rng.standard_normal(len(t))
        else:
            self.fk_failures += 1  # the receiver stays where it was; the load cells read as before
        self._lengths, self._time = L, time

    def feedback(self) -> DriveFeedback | None:
        if self._lengths is None:
            return None
        return DriveFeedback(self.clock.now(), self._lengths / self.r_drum,
                             None if self._tensions is None else self._tensions.copy(), self.fault)

    def close(self) -> None:
        pass


class TwinWeather:
    """The twin's anemometer (``Weather``): the world's wind at the time asked, as speed and the
    direction it comes from (east of north)."""

    def __init__(self, world: TwinWorld):
        self.world = world

    def wind(self, time: _dt.datetime) -> WindReading | None:
        w = self.world.wind_at(time)
        speed = float(np.hypot(w[0], w[1]))
        direction = float(np.arctan2(-w[0], -w[1]) % (2 * np.pi)) if speed > 0 else math.nan
        return WindReading(time, speed, direction)


def twin_backends(cfg, plant, clock, *, seed: int = 0, **world_kwargs):
    """The twin's (frames, drives, weather, world) for a resolved run configuration (its start,
    end, cameras, frame rate and control period)."""
    world = TwinWorld(plant, cfg.start_utc, cfg.end_utc, cfg.rates.control_period_s, seed=seed, **world_kwargs)
    from .twin_images import twin_frames  # [twin] frames = "images": rendered frames, detected in workers

    frames = twin_frames(cfg, world)
    return frames, TwinDrives(world, clock), TwinWeather(world), world

"""The twin backends: the digital twin (``cabletrack.sim``) behind the runtime's interfaces.

One :class:`TwinWorld` holds the true plant (``sim.twin.TruePlant``, seeded errors), its weather and
the receiver's true pose; three thin views of it implement the interfaces of
``runtime.backends``:

- :class:`TwinFrames` (``FrameSource``): every camera's frame at the frame rate, fast mode: the
  LEDs projected through the TRUE cameras from the true pose at the frame's time, with centroid
  noise, occlusion and spurious blobs (``sim.observations.simulate_observations``, as
  ``sim.sensor``'s fast mode); a camera can be silenced over a time window (a fault);
- :class:`TwinDrives` (``Drives``): the true plant's winches as servos move them: each drum follows
  its set-point with a first-order lag (``response_s``, default 0.2 s) within the winch's speed and
  acceleration limits (``plant.winch.max_speed_m_s``, ``max_accel_m_s2``), integrated over the time
  between commands (and up to each frame's time: the world is advanced lazily, see
  :meth:`TwinWorld.advance`); the receiver settles where the true plant's forward kinematics puts it
  for the drums' actual lengths under the true loads and the wind (quasi-static: the cables'
  dynamics are much faster than the drums'); drum angles (the actual rope length / nominal drum
  radius, what the encoders read) and load-cell tensions (1 % + 20 N noise, as the runner's) come back;
- :class:`TwinWeather` (``Weather``): the twin's wind at the anemometer.

Faults, a documented part of the twin (for tests and drills, never monkeypatching):
``TwinFrames.silence`` (a camera sends nothing), ``TwinFrames.corrupt`` (wrong blobs: scattered to
random places near the LEDs' image, or none, so the poses are invalid),
``TwinDrives.stop_answering`` (the drives neither take set-points nor report: their last set-point
is held by the drives' own loop) and ``TwinWorld.gust`` (the wind blows at a given speed, on the
plant and at the anemometer).

The plant survives a crash of the service: with ``state_path`` the drives write the twin's plant
state (the drums' lengths, speeds and set-points, the receiver's true pose, the time) after every
command, atomically (a temporary file renamed over it: a crash leaves the old state or the new,
never half of one; not synced to the disk: a power loss takes the twin with it), and a restarted twin
(:meth:`TwinDrives.restore`) continues where it was.

The world draws its randomness as ``sim.runner.run_day`` does (one seed, spawned in the same order:
twin, wind, sensor, misc) and samples the wind and the cable temperature on the same control-period
grid, so a twin run and ``simulate`` over the same window and seed share the true plant and the wind.
The runtime never imports this module: ``cli.run`` builds the backends and hands them over.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import pandas as pd

from cabletrack.cdpr.drum import drum_from_plant
from cabletrack.control.safety import stow_pose
from cabletrack.sim.observations import simulate_observations
from cabletrack.sim.twin import TwinErrors, WindSpec, twin_world

from .backends import TICK_CAMERA, Blobs, DriveFeedback, Frame, WindReading

__all__ = ["TwinWorld", "TwinFrames", "TwinDrives", "TwinWeather", "twin_backends", "twin_state_path",
           "RESPONSE_S"]

RESPONSE_S = 0.2  # the winch servo's response time (first-order lag) [s]
SERVO_STEP_S = 0.01  # the servo's integration step [s]
SETTLE_TOL_M = 2e-5  # drums that moved less than this since the last settle leave the receiver where it is [m]
SETTLE_INTERVAL_S = 1.0  # while the drums move, the receiver is re-settled at most this often (and once they stop) [s]
STATE_VERSION = 1


def _utc(t) -> _dt.datetime:
    return pd.Timestamp(t).tz_convert("UTC").to_pydatetime()


def _window(start, end, what: str):
    a, b = _utc(start), _utc(end)
    if not b > a:
        raise ValueError(f"{what}: the window's end ({b.isoformat()}) must be after its start ({a.isoformat()})")
    return a, b


def twin_state_path(telemetry_path) -> Path:
    """Where the twin keeps its plant state beside a telemetry database: ``<db>.twin.json``."""
    p = Path(telemetry_path)
    return p.with_name(p.name + ".twin.json")


class TwinWorld:
    """The twin's world over a run window.

    plant: nominal Plant; start, end: timezone-aware; step_s: the control period, the grid of the wind
    and temperature samples [s]; seed: one seed (``run_day``'s order); errors, wind: the twin's error
    sizes and wind; kinematics: 'catenary' | 'straight'; noise_px: centroid noise [px]; spurious:
    mean spurious blobs per camera and frame.

    Attributes: true (TruePlant), T_W_R (4, 4) the receiver's true pose now, cameras_true (the true
    camera models, the plant's order), layout (LedLayout), drives (the TwinDrives moving it, or None).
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
        self.T_at_command = self.T_W_R.copy()
        self.cameras_true = [c.with_pose(T) for c, T in zip(cameras_from_plant(plant), self.true.camera_T_C_W)]
        self.layout = LedLayout.from_plant(plant)
        self.noise_px, self.spurious = float(noise_px), float(spurious)
        self.drives: "TwinDrives | None" = None
        self._gusts: list[tuple[_dt.datetime, _dt.datetime, float]] = []

    def _k(self, t: _dt.datetime) -> int:
        """The grid sample in force at t (the latest at or before it; the first before the start)."""
        k = int(math.floor((t - self.start).total_seconds() / self.step_s + 1e-9))
        return min(max(k, 0), len(self.grid) - 1)

    def gust(self, start, end, speed_m_s: float) -> None:
        """A fault: in [start, end) the wind blows at ``speed_m_s`` [m/s] (its direction the twin's),
        on the plant and at the anemometer."""
        a, b = _window(start, end, "gust")
        if not (math.isfinite(speed_m_s) and speed_m_s >= 0):
            raise ValueError(f"gust speed_m_s must be a finite number >= 0 [m/s], got {speed_m_s!r}")
        self._gusts.append((a, b, float(speed_m_s)))

    def wind_at(self, t: _dt.datetime) -> np.ndarray:
        """Wind velocity (3,) in W at t [m/s]."""
        w = self.wind_W[self._k(t)]
        for a, b, v in self._gusts:
            if a <= t < b:
                h = float(np.hypot(w[0], w[1]))
                d = w / h if h > 0 else np.array([0.0, -1.0, 0.0])  # calm: a gust from the north
                return np.array([d[0] * v, d[1] * v, 0.0]) if h > 0 else d * v
        return w

    def temperature_at(self, t: _dt.datetime) -> float:
        """Cable temperature at t [degC]."""
        return float(self.temperature_c[self._k(t)])

    def advance(self, t: _dt.datetime) -> None:
        """Move the plant to time t: the drums follow their set-points up to t and the receiver
        settles (a no-op for a time not after the plant's)."""
        if self.drives is not None:
            self.drives.advance(t)

    def pose_at(self, t: _dt.datetime) -> np.ndarray:
        """The receiver's true pose (4, 4) at t as the drives' state predicts it (the frames' view:
        a frame made ahead of a command does not move the plant; the command acts at its own time)."""
        return self.T_W_R if self.drives is None else self.drives.pose_at(t)

    def truth(self) -> np.ndarray:
        """The receiver's true pose T_W_R (4, 4) at the last command's time, before that command
        moved it (what the frames of that cycle saw; a copy)."""
        return self.T_at_command.copy()


class TwinFrames:
    """The cameras of the twin (``FrameSource``), fast mode: one frame per camera and trigger at
    ``frame_rate_hz`` from the world's start (or ``from_time``: a restart) to its end, frame ids
    counted from the world's start, exposure ``exposure_s``. Frames are made when they are asked for
    (a generator), so each sees the true pose at that moment. Faults: ``silence(camera, start, end)``:
    the camera sends nothing in [start, end); ``corrupt(camera, start, end)``: its blobs are wrong."""

    def __init__(self, world: TwinWorld, cameras: Sequence[str], frame_rate_hz: float, *, exposure_s: float = 1e-3,
                 from_time: _dt.datetime | None = None):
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
        self._k0 = 0 if from_time is None else max(0, math.ceil((from_time - world.start) / self.period - 1e-9))
        self._silent: list[tuple[str, _dt.datetime, _dt.datetime]] = []
        self._corrupt: list[tuple[str, _dt.datetime, _dt.datetime, str]] = []
        self._closed = False

    def _check(self, camera: str) -> None:
        if camera not in self.cameras:
            raise ValueError(f"no camera {camera!r} among {list(self.cameras)}")

    def silence(self, camera: str, start: _dt.datetime, end: _dt.datetime) -> None:
        """A fault: ``camera`` sends no frame in [start, end)."""
        self._check(camera)
        self._silent.append((camera, *_window(start, end, "silence")))

    def corrupt(self, camera: str, start: _dt.datetime, end: _dt.datetime, *, how: str = "scatter") -> None:
        """A fault: in [start, end) the blobs of ``camera`` are wrong (the frames come, the poses are
        invalid). how: ``scatter``: every blob moved to a uniformly random place within 300 px of the
        LEDs' image (a detector gone wrong; the pose's cold start searches such a set up to its
        bound, about a second on mosaic-30m); ``blank``: no blob at all (fog on the LEDs, a detector that finds nothing)."""
        self._check(camera)
        if how not in ("scatter", "blank"):
            raise ValueError(f"corrupt how={how!r}: expected 'scatter' or 'blank'")
        self._corrupt.append((camera, *_window(start, end, "corrupt"), how))

    def frames(self) -> Iterator[Frame]:
        w, k = self.world, self._k0
        while not self._closed:
            t = w.start + k * self.period
            if t > w.end:
                return
            yield Frame(TICK_CAMERA, k, t)  # the observations of t only once the cycle has come to t
            obs = simulate_observations(self._models, w.layout, w.pose_at(t), w.rng_sensor, noise_px=w.noise_px,
                                        spurious=w.spurious)
            for name in self.cameras:
                if any(c == name and a <= t < b for c, a, b in self._silent):
                    continue
                uv = np.asarray(obs.uv[name], float).reshape(-1, 2)
                how = next((h for c, a, b, h in self._corrupt if c == name and a <= t < b), None)
                if how == "blank":
                    uv = uv[:0]
                elif how == "scatter" and len(uv):
                    lo, hi = uv.min(axis=0) - 300.0, uv.max(axis=0) + 300.0
                    uv = w.rng_misc.uniform(lo, hi, size=uv.shape)
                # the detector does not know its noise: NaN, the pose stage assumes its own sigma
                yield Frame(name, k, t, self.exposure_s, blobs=Blobs(uv, np.full(len(uv), np.nan)))
            k += 1

    def close(self) -> None:
        self._closed = True


class TwinDrives:
    """The true plant's winches (``Drives``) as servos move them: see the module docstring.

    clock: the run's clock (the drives measure continuously: feedback is the drums' state at the
    clock's time); response_s: the servo's response time, the time constant of its first-order lag
    [s] (0: the drums jump to their set-points, within the speed and acceleration limits);
    state_path: where the plant state is written after every command (None: not persisted)."""

    def __init__(self, world: TwinWorld, clock, *, response_s: float = RESPONSE_S, state_path=None,
                 ideal: bool = False):
        if not (math.isfinite(response_s) and response_s >= 0):
            raise ValueError(f"response_s must be a finite number >= 0 [s], got {response_s!r}")
        self.world, self.clock = world, clock
        world.drives = self
        self.cables = tuple(c.name for c in world.plant.cables)
        self.v_max = float(world.plant.winch.max_speed_m_s)
        self.a_max = float(world.plant.winch.max_accel_m_s2)
        self.drum = drum_from_plant(world.plant)  # the drums' angles for their lengths, with the rope's layers
        self.response_s = float(response_s)
        # ideal: the drums are at their set-point at once; for drums behind a drive's own profile
        # generator (the twin's CiA 402 nodes: the node is the servo, it steps its demand position
        # within the winch's speed; a second servo model here would rate-limit twice)
        self.ideal = bool(ideal)
        self.state_path = None if state_path is None else Path(state_path)
        self._x: np.ndarray | None = None  # the drums' rope lengths [m]
        self._v: np.ndarray | None = None  # their speeds [m/s]
        self._set: np.ndarray | None = None  # the set-points they follow [m]
        self._time: _dt.datetime | None = None  # the time the drums' state is at
        self._settled: tuple[np.ndarray, int, _dt.datetime] | None = None  # (lengths, wind sample, time)
        self._tensions: np.ndarray | None = None
        self._last_fb: DriveFeedback | None = None
        self._peek = None  # the last pose_at's settled (lengths, wind sample, time, pose)
        self._track = None  # the last pose_at's drums (lengths, speeds, time)
        self._deaf: list[tuple[_dt.datetime, _dt.datetime]] = []
        self.fault = ""
        self.fk_failures = 0
        self.settles = 0

    # --- faults ---------------------------------------------------------------------------
    def stop_answering(self, start: _dt.datetime, end: _dt.datetime) -> None:
        """A fault: in [start, end) the drives take no set-points and report nothing (their feedback
        stays the last one, with its time); their own loop holds the last set-point."""
        self._deaf.append(_window(start, end, "stop_answering"))

    def _answering(self, t: _dt.datetime) -> bool:
        return not any(a <= t < b for a, b in self._deaf)

    # --- the servo --------------------------------------------------------------------------
    def _integrate(self, dt: float, x: np.ndarray, v: np.ndarray) -> None:
        """The drums (lengths x, speeds v, changed in place) over dt [s] toward the set-points: speed
        demand = the error over the response time, within the speed limit and the braking speed
        sqrt(2 a e) that stops at the set-point; speed changes within the acceleration limit."""
        s, h_max = self._set, SERVO_STEP_S
        if self.ideal:
            x[:], v[:] = s, 0.0
            return
        tau, vm, am = self.response_s, self.v_max, self.a_max
        left = dt
        while left > 1e-12:
            e = s - x
            if np.all(np.abs(e) < 1e-7) and np.all(np.abs(v) < 1e-6):  # 0.1 um, 1 um/s
                x[:], v[:] = s, 0.0  # at rest on the set-point
                return
            h = min(h_max, left)
            ae = np.abs(e)
            demand = np.sign(e) * np.minimum(np.minimum(vm, np.sqrt(2 * am * ae)),
                                             ae / tau if tau > 0 else np.inf)
            v += np.clip(demand - v, -am * h, am * h)
            x += v * h
            left -= h

    def _equilibrium(self, x: np.ndarray, t: _dt.datetime, T_prior: np.ndarray):
        """The true plant's receiver for drum lengths x at t: (T_W_R (4, 4), tensions (n,)) or None."""
        w = self.world
        res, fki, _ = w.true.settle(x, w.temperature_at(t), w.wind_at(t), T_prior, T_fallback=T_prior)
        self.settles += 1
        if not fki.balanced:
            self.fk_failures += 1  # the receiver stays where it was; the load cells read as before
            return None
        return np.asarray(res.T_W_R, dtype=float), np.asarray(res.tensions, dtype=float)

    def _needs_settle(self, x, v, t, ref) -> bool:
        x0, k0, t0 = ref
        moved = float(np.max(np.abs(x - x0)))
        still = bool(np.all(v == 0.0))
        return self.world._k(t) != k0 or (moved > SETTLE_TOL_M and (still or (t - t0).total_seconds() >= SETTLE_INTERVAL_S))

    def advance(self, t: _dt.datetime) -> None:
        """The drums up to time t, then the receiver re-settled if they moved (see the constants)."""
        if self._x is None or t <= self._time:
            return
        self._integrate((t - self._time).total_seconds(), self._x, self._v)
        self._time = t
        if self._needs_settle(self._x, self._v, t, self._settled):
            self._settle(t)
        self._peek = self._track = None

    def _settle(self, t: _dt.datetime) -> None:
        """The receiver where the drums' lengths now put it; the load cells read its tensions."""
        w = self.world
        eq = self._equilibrium(self._x, t, w.T_W_R)
        if eq is not None:
            w.T_W_R, tn = eq
            rng = w.rng_misc
            self._tensions = tn * (1 + 0.01 * rng.standard_normal(len(tn))) + 20 * rng.standard_normal(len(tn))
        self._settled = (self._x.copy(), w._k(t), t)

    def pose_at(self, t: _dt.datetime) -> np.ndarray:
        """The receiver's pose (4, 4) at t from the drums' state now and their set-points, without
        moving the plant's state (:meth:`TwinWorld.pose_at`)."""
        w = self.world
        if self._x is None or t <= self._time:
            return w.T_W_R
        # the drums' predicted state goes on from the last prediction (the frames come in order)
        if self._track is None or t < self._track[2]:
            self._track = (self._x.copy(), self._v.copy(), self._time)
        x, v, t_from = self._track
        self._integrate((t - t_from).total_seconds(), x, v)
        self._track = (x, v, t)
        ref = self._peek or (self._settled[0], self._settled[1], self._settled[2], w.T_W_R)
        if not self._needs_settle(x, v, t, ref[:3]):
            return ref[3]
        eq = self._equilibrium(x, t, ref[3])
        T = ref[3] if eq is None else eq[0]
        self._peek = (x.copy(), w._k(t), t, T)
        return T

    def command(self, time: _dt.datetime, lengths_m: np.ndarray) -> None:
        L = np.asarray(lengths_m, dtype=float)
        if not self._answering(time):
            return  # the set-point never reaches the drives
        if L.shape != (len(self.cables),) or not np.all(np.isfinite(L)):
            self.fault = f"set-points must be {len(self.cables)} finite lengths [m], got shape {L.shape}"
            return
        if self._x is None:  # the first set-point: the drums were parked there
            self._x, self._v, self._time = L.copy(), np.zeros_like(L), time
            self._set = L.copy()
            self._settle(time)
        else:
            self.advance(time)
        self.world.T_at_command = self.world.T_W_R.copy()
        self._set = L.copy()
        self._peek = self._track = None
        self._save(time)

    def feedback(self) -> DriveFeedback | None:
        if self._x is None:
            return None
        now = self.clock.now()
        deaf = [a for a, b in self._deaf if a <= now < b]
        if deaf:  # the last report came when the drives went quiet
            t = min(deaf)
            if self._last_fb is not None and self._last_fb.time >= t:
                return self._last_fb
            now = t
        self.advance(now)
        self._last_fb = DriveFeedback(max(now, self._time) if not deaf else now, self.drum.angle_from_length(self._x),
                                      None if self._tensions is None else self._tensions.copy(), self.fault)
        return self._last_fb

    # --- the plant's state across a crash of the service ----------------------------------
    def _save(self, time: _dt.datetime) -> None:
        if self.state_path is None:
            return
        from cabletrack.exchange.atomic import temporary_name

        # atomic against a crash of the process (a rename), not synced: a power loss takes the
        # twin's plant with it anyway, and an fsync per command would cost more than the cycle
        tmp = temporary_name(self.state_path)
        tmp.write_text(json.dumps({
            "kind": "cabletrack twin plant state", "version": STATE_VERSION, "time_utc": time.isoformat(),
            "cables": list(self.cables), "lengths_m": self._x.tolist(), "speeds_m_s": self._v.tolist(),
            "setpoints_m": self._set.tolist(), "T_W_R": self.world.T_W_R.tolist(),
            "tensions_n": None if self._tensions is None else self._tensions.tolist()}), encoding="utf-8")
        os.replace(tmp, self.state_path)

    def restore(self, path=None) -> _dt.datetime | None:
        """Continue from the plant state written by a previous twin (``path``, default ``state_path``);
        returns its time, or None when there is none (a fresh plant). Raises ValueError naming the
        file for a state that does not fit (another plant, a broken file)."""
        p = Path(path) if path is not None else self.state_path
        if p is None or not p.is_file():
            return None
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
            if d.get("kind") != "cabletrack twin plant state" or d.get("version") != STATE_VERSION:
                raise ValueError(f"not a twin plant state of version {STATE_VERSION}")
            if d["cables"] != list(self.cables):
                raise ValueError(f"its cables {d['cables']} are not this plant's {list(self.cables)}")
            arrays = [np.array(d[k], float) for k in ("lengths_m", "speeds_m_s", "setpoints_m")]
            T = np.array(d["T_W_R"], float)
            t = _dt.datetime.fromisoformat(d["time_utc"])
            if any(a.shape != (len(self.cables),) for a in arrays) or T.shape != (4, 4) or t.tzinfo is None:
                raise ValueError("arrays of the wrong shape or a time without its offset")
        except (OSError, KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{p}: cannot restore the twin's plant state ({err})") from None
        self._x, self._v, self._set = arrays
        self._time = t.astimezone(_dt.timezone.utc)
        self.world.T_W_R = T
        self.world.T_at_command = T.copy()
        self._tensions = None if d.get("tensions_n") is None else np.array(d["tensions_n"], float)
        self._settled = (self._x.copy(), self.world._k(self._time), self._time)
        return self._time

    def close(self) -> None:
        pass


class TwinWeather:
    """The twin's anemometer (``Weather``): the world's wind at the time asked (gusts included), as
    speed and the direction it comes from (east of north)."""

    def __init__(self, world: TwinWorld):
        self.world = world

    def wind(self, time: _dt.datetime) -> WindReading | None:
        w = self.world.wind_at(time)
        speed = float(np.hypot(w[0], w[1]))
        direction = float(np.arctan2(-w[0], -w[1]) % (2 * np.pi)) if speed > 0 else math.nan
        return WindReading(time, speed, direction)


def twin_backends(cfg, plant, clock, *, seed: int = 0, response_s: float = RESPONSE_S, state_path=None,
                  from_time: _dt.datetime | None = None, **world_kwargs):
    """The twin's (frames, drives, weather, world) for a resolved run configuration (its start,
    end, cameras, frame rate and control period). The world spans the configuration's window;
    from_time: the frames start there (a restart); response_s, state_path: :class:`TwinDrives`'."""
    world = TwinWorld(plant, cfg.start_utc, cfg.end_utc, cfg.rates.control_period_s, seed=seed, **world_kwargs)
    from .twin_images import twin_frames  # [twin] frames = "images": rendered frames, detected in workers

    frames = twin_frames(cfg, world, from_time=from_time)
    drives = TwinDrives(world, clock, response_s=response_s, state_path=state_path)
    return frames, drives, TwinWeather(world), world

"""The run configuration (``run.toml``): a pydantic schema, validated before anything starts.

An invalid file gets an error that names each key, its value and what was expected, as plant files
do; then :func:`resolve` checks the file against its plant (the cameras named must be the plant's,
drives need a cable robot) and fills the defaults that come from the plant. Relative paths are
relative to the folder of the file. Every key has a default, so ``default_config(plant, backend)``
is a whole configuration (``cabletrack run --plant P --backend twin``). Example::

    plant = "mosaic-30m"
    speed = 60                     # 1: real time; > 1 or "max": faster (twin and replay only)
    start_utc = 2026-06-21T12:00:00Z
    end_utc = 2026-06-21T13:00:00Z
    cameras = []                   # empty: all of the plant's

    [backend]
    frames = "twin"                # twin | replay
    drives = "twin"                # twin | none (the measuring system alone)
    weather = "twin"               # twin | replay

    [replay]
    frames = "day.jsonl"           # an observations JSON Lines file, or a folder of images
    timestamps = "timestamps.csv"  # in the folder of images
    weather = "wind.csv"           # time_utc,speed_m_s[,direction_deg]

    [rates]
    frame_rate_hz = 10.0
    control_period_s = 5.0         # default: the plant's controller.step_s

    [grouping]
    by = "frame_id"                # frame_id | timestamp
    tolerance_s = 0.025            # default: a quarter of the frame period
    deadline_s = 0.15              # default: 1.5 frame periods

    [timeouts]
    camera_missing_frames = 3      # a camera is lost after this many frame periods without a frame
    pose_s = 30.0                  # no valid pose for this long: STOW
    hold_s = 60.0                  # HOLD for longer than this: STOW
    drive_s = 1.0                  # no drive feedback for this long: ESTOP
    weather_s = 60.0               # no wind reading for this long: STOW
    calm_s = 600.0                 # after a gust, calm for this long before resuming
    wind_resume_fraction = 0.8     # calm: at or below this fraction of the design wind

    [states]
    elevation_hysteresis_deg = 1.0 # the sun must be this much above the plant's minimum to resume
    safe_state = "STOW"            # where the service brings the receiver before it exits

    [telemetry]
    path = "telemetry.sqlite"
    batch = 1                      # cycles per transaction: at most this many lost to a crash
    synchronous = "NORMAL"         # NORMAL (crash-safe) | FULL (also durable against power loss)

    [opcua]                        # the OPC UA server (runtime.opcua.config; docs/opcua.md)
    enabled = false
    [web]                          # the operator's page (docs/web.md)
    enabled = true
    host = "127.0.0.1"             # this machine only
    port = 8765                    # 0: any free port
    users = "users.toml"           # who may log in (cabletrack users add); none: view only

    [identification]               # online self-calibration (docs/cdpr.md; runtime.online)
    every_s = 3600.0               # identify the robot every hour of tracking; none (default): never
    sample_every_s = 60.0          # one sample a minute of tracking
"""

from __future__ import annotations

import datetime as _dt
import math
import tomllib
from pathlib import Path
from typing import Literal, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from cabletrack.plant import Plant, PlantError, load_plant
from cabletrack.plant.io import format_validation_error

from .opcua.config import OpcuaConfig
from .canopen.config import CanopenConfig
from .detection import Detection as _Detection
from .gige import Gige as _Gige
from .twin_images import Twin as _Twin

__all__ = ["RunConfigError", "RunConfig", "Backends", "Replay", "Rates", "Grouping", "Timeouts", "States",
           "Telemetry", "Web", "Identification", "run_config_from_dict", "load_run_config", "resolve", "default_config"]

# backends that only simulate or replay, so that time may run faster than the wall's
_NOT_LIVE = {"twin", "replay", "none"}


class RunConfigError(ValueError):
    """A run configuration that cannot be used; the message names each key, its value and what was expected."""


class _Strict(BaseModel):
    """Unknown keys are errors (a typo is caught before the service starts)."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class Backends(_Strict):
    frames: Literal["twin", "replay", "gige"] = Field("twin", description="Where frames come from.")
    drives: Literal["twin", "none", "canopen"] = Field("twin", description="Where set-points go; none: measuring only; canopen: CiA 402 drives ([canopen]).")
    weather: Literal["twin", "replay"] = Field("twin", description="Where wind readings come from.")


class Replay(_Strict):
    frames: str | None = Field(None, description="Observations JSON Lines file, or a folder of images.")
    timestamps: str = Field("timestamps.csv", description="The timestamps file in the folder of images.")
    weather: str | None = Field(None, description="Wind CSV: time_utc,speed_m_s[,direction_deg].")


class Rates(_Strict):
    frame_rate_hz: float = Field(10.0, gt=0, le=1000, description="Frame rate of the cameras. [Hz]")
    control_period_s: float | None = Field(None, gt=0, le=60, description="Control period; default the plant's. [s]")


class Grouping(_Strict):
    by: Literal["frame_id", "timestamp"] = "frame_id"
    tolerance_s: float | None = Field(None, gt=0, description="Spread of one trigger's timestamps. [s]")
    deadline_s: float | None = Field(None, gt=0, description="How long a frame set waits for its cameras. [s]")


class Timeouts(_Strict):
    camera_missing_frames: int = Field(3, ge=1, le=1000)
    pose_s: float = Field(30.0, gt=0, description="No valid pose for this long stows. [s]")
    hold_s: float = Field(60.0, gt=0, description="HOLD longer than this stows. [s]")
    drive_s: float = Field(1.0, gt=0, description="No drive feedback for this long is ESTOP. [s]")
    weather_s: float = Field(60.0, gt=0, description="No wind reading for this long stows. [s]")
    calm_s: float = Field(600.0, ge=0, description="Calm needed after a gust before resuming. [s]")
    wind_resume_fraction: float = Field(0.8, gt=0, le=1, description="Calm: at most this fraction of the design wind. [1]")


class States(_Strict):
    elevation_hysteresis_deg: float = Field(1.0, ge=0, le=10, description="Resume margin above the minimum elevation. [deg]")
    safe_state: Literal["STOW", "HOLD"] = Field("STOW", description="Where the receiver goes before the service exits.")


class Telemetry(_Strict):
    path: str = "telemetry.sqlite"
    batch: int = Field(1, ge=1, le=1000, description="Cycles per transaction.")
    synchronous: Literal["NORMAL", "FULL"] = "NORMAL"


class Web(_Strict):
    """The operator's web page (cabletrack.web): served on ``host``:``port`` while the service runs;
    ``users``: the users file (cabletrack users add) whose users may log in; without it, view only."""

    enabled: bool = Field(True, description="Serve the operator's page while the service runs.")
    host: str = Field("127.0.0.1", description="Address to bind; 127.0.0.1 keeps the page on this machine.")
    port: int = Field(8765, ge=0, le=65535, description="TCP port (0: any free port).")
    users: str | None = Field(None, description="The users file; none: the page shows, nobody commands.")


class Identification(_Strict):
    """Online self-calibration (control.online_identification, in a child process: runtime.online):
    every ``every_s`` of tracking the robot is identified from its own samples and the controller
    takes the identified model when it fits them better; None: the nominal model all along."""

    every_s: float | None = Field(None, ge=60, description="Tracking time between fits; none: no online identification. [s]")
    sample_every_s: float = Field(60.0, gt=0, description="One sample per this much tracking. [s]")
    max_samples: int = Field(150, ge=10, le=5000, description="A fit uses at most this many samples (thinned evenly).")
    model: str | None = Field(None, description="The controller's model: the robot identified in this file "
                              "(`cabletrack cdpr identify -o id.json`) instead of the plant file's; online fits "
                              "are judged against it.")

    def online_config(self):
        """The control.OnlineIdentificationConfig, or None when off."""
        if self.every_s is None:
            return None
        from cabletrack.control.online_identification import OnlineIdentificationConfig

        return OnlineIdentificationConfig(every_s=self.every_s, sample_every_s=self.sample_every_s,
                                          min_samples=min(40, self.max_samples), max_samples=self.max_samples)


class RunConfig(_Strict):
    plant: str = Field(description="A preset name or a plant TOML file.")
    speed: Union[Literal["max"], float] = Field(1.0, description="1: real time; > 1 faster; max: as fast as the sources.")
    start_utc: _dt.datetime | None = Field(None, description="Start of the run (twin: default now; replay: skip to).")
    end_utc: _dt.datetime | None = Field(None, description="End of the run (default: run until stopped or the recording ends).")
    cameras: list[str] = Field(default_factory=list, description="Cameras to use; empty: all of the plant's.")
    camera_network: str | None = Field(None, description="The calibrated camera network the pose is measured with "
                                       "(`calib extrinsic`'s world-frame file); default: the plant's design cameras.")
    backend: Backends = Backends()
    replay: Replay = Replay()
    rates: Rates = Rates()
    grouping: Grouping = Grouping()
    timeouts: Timeouts = Timeouts()
    states: States = States()
    telemetry: Telemetry = Telemetry()
    opcua: OpcuaConfig = OpcuaConfig()
    canopen: CanopenConfig = CanopenConfig()
    web: Web = Web()
    identification: Identification = Identification()
    twin: _Twin = _Twin()
    detection: _Detection = _Detection()
    gige: _Gige = _Gige()

    @field_validator("speed", mode="before")
    @classmethod
    def _speed(cls, v):
        if v == "max":
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ValueError("expected a number > 0 (1 is real time) or 'max'")
        return float(v)

    @field_validator("start_utc", "end_utc")
    @classmethod
    def _aware(cls, v):
        if v is not None and v.tzinfo is None:
            raise ValueError("the time must carry its UTC offset, e.g. 2026-06-21T12:00:00Z")
        return None if v is None else v.astimezone(_dt.timezone.utc)

    @field_validator("cameras")
    @classmethod
    def _unique(cls, v):
        if len(set(v)) != len(v):
            raise ValueError(f"camera names must be unique, got {v}")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "RunConfig":
        b = self.backend
        live = sorted({b.frames, b.drives, b.weather} - _NOT_LIVE - ({"canopen"} if self.canopen.twin else set())
                      - ({"gige"} if self.gige.twin_served else set()))
        if self.speed != 1 and live:
            raise ValueError(f"speed {self.speed!r}: only twin and replay backends run faster than real time, "
                             f"and {live} is live")
        if b.frames == "gige" and not self.gige.cameras:
            raise ValueError("backend.frames = 'gige' needs [[gige.cameras]] entries (name, address)")
        if b.frames == "replay" and not self.replay.frames:
            raise ValueError("backend.frames = 'replay' needs replay.frames (an observations file or a folder of images)")
        if b.weather == "replay" and not self.replay.weather:
            raise ValueError("backend.weather = 'replay' needs replay.weather (a wind CSV file)")
        if b.frames == "replay" and b.drives == "twin":
            raise ValueError("backend.drives = 'twin' with backend.frames = 'replay': the recorded frames do not see "
                             "the twin's receiver; use drives = 'none' to measure a recording")
        if self.start_utc and self.end_utc and self.end_utc <= self.start_utc:
            raise ValueError(f"end_utc ({self.end_utc.isoformat()}) must be after start_utc ({self.start_utc.isoformat()})")
        return self

    @property
    def frame_period_s(self) -> float:
        """1 / frame rate. [s]"""
        return 1.0 / self.rates.frame_rate_hz

    @property
    def tolerance_s(self) -> float:
        """Grouping tolerance: given, or a quarter of the frame period. [s]"""
        return self.grouping.tolerance_s or 0.25 * self.frame_period_s

    @property
    def deadline_s(self) -> float:
        """Grouping deadline: given, or 1.5 frame periods. [s]"""
        return self.grouping.deadline_s or 1.5 * self.frame_period_s


def _resolve_paths(cfg: RunConfig, base: Path) -> RunConfig:
    def p(v):
        return v if v is None or Path(v).is_absolute() else str(base / v)

    plant = cfg.plant if not cfg.plant.endswith(".toml") else p(cfg.plant)
    return cfg.model_copy(update={
        "plant": plant,
        "replay": cfg.replay.model_copy(update={"frames": p(cfg.replay.frames), "weather": p(cfg.replay.weather)}),
        "telemetry": cfg.telemetry.model_copy(update={"path": p(cfg.telemetry.path)}),
        "gige": cfg.gige.model_copy(update={"twin_truth": p(cfg.gige.twin_truth)}),
        "opcua": cfg.opcua.relative_to(base),
        "web": cfg.web.model_copy(update={"users": p(cfg.web.users)})})


def run_config_from_dict(data: dict, source: str = "<dict>", *, base_dir=None) -> RunConfig:
    """Validate a run configuration given as a dict (as parsed from TOML); relative paths are made
    relative to ``base_dir`` when given. Raises RunConfigError naming each key, value and expectation."""
    try:
        cfg = RunConfig.model_validate(data)
    except ValidationError as err:
        raise RunConfigError(format_validation_error(err, source, what="the run configuration",
                                                     unit_suffixes="_s, _hz, _deg")) from None
    return cfg if base_dir is None else _resolve_paths(cfg, Path(base_dir))


def load_run_config(path) -> RunConfig:
    """A run configuration from a TOML file (paths in it relative to its folder)."""
    path = Path(path)
    if not path.is_file():
        raise RunConfigError(f"no run configuration {str(path)!r}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise RunConfigError(f"{path}: not valid TOML: {err}") from None
    return run_config_from_dict(data, str(path), base_dir=path.parent)


def resolve(cfg: RunConfig) -> tuple[RunConfig, Plant]:
    """Check a configuration against its plant and fill the plant's defaults (all cameras, the
    control period); returns the filled configuration and the plant. Raises RunConfigError before
    anything starts: an unknown plant or camera, drives without a cable robot, a recording that is
    not there."""
    try:
        plant = load_plant(cfg.plant)
    except PlantError as err:
        raise RunConfigError(f"plant = {cfg.plant!r}: {err}") from None
    names = [c.name for c in plant.cameras]
    unknown = [c for c in cfg.cameras if c not in names]
    if unknown:
        raise RunConfigError(f"cameras = {cfg.cameras}: unknown camera(s) {unknown}; the plant {plant.name!r} "
                             f"has {names}")
    gige = [c.name for c in cfg.gige.cameras] if cfg.backend.frames == "gige" else []
    if [c for c in gige if c not in names]:
        raise RunConfigError(f"gige.cameras: unknown camera(s) {[c for c in gige if c not in names]}; the plant "
                             f"{plant.name!r} has {names}")
    if gige and [c for c in cfg.cameras if c not in gige]:
        raise RunConfigError(f"cameras = {cfg.cameras}: {[c for c in cfg.cameras if c not in gige]} have no "
                             f"[[gige.cameras]] entry (an address)")
    cameras = list(cfg.cameras) or gige or names
    if not cameras:
        raise RunConfigError(f"plant = {cfg.plant!r}: the plant has no cameras to run with")
    if cfg.backend.drives != "none" and not plant.has_cable_robot:
        raise RunConfigError(f"backend.drives = {cfg.backend.drives!r}: the plant {plant.name!r} has no cable robot; "
                             f"use drives = 'none'")
    if cfg.backend.drives == "canopen":
        try:
            cfg.canopen.ids_for([c.name for c in plant.cables])
        except ValueError as err:
            raise RunConfigError(str(err)) from None
    for key, path in (("replay.frames", cfg.replay.frames if cfg.backend.frames == "replay" else None),
                      ("replay.weather", cfg.replay.weather if cfg.backend.weather == "replay" else None)):
        if path is not None and not Path(path).exists():
            raise RunConfigError(f"{key} = {path!r}: no such file or folder")
    if cfg.identification.model is not None and cfg.backend.drives != "none":
        from cabletrack.cdpr.identification_file import read_identification

        try:
            read_identification(cfg.identification.model, plant)
        except ValueError as err:
            raise RunConfigError(f"identification.model = {cfg.identification.model!r}: {err}") from None
    measuring_cameras(cfg, plant, cameras)  # a missing or wrong calibration stops the run here
    period = cfg.rates.control_period_s or plant.controller.step_s
    filled = cfg.model_copy(update={"cameras": cameras,
                                    "rates": cfg.rates.model_copy(update={"control_period_s": period})})
    return filled, plant


def measuring_cameras(cfg: RunConfig, plant: Plant, cameras=None) -> list:
    """The camera models the pose is measured with, in the order of ``cameras`` (default
    ``cfg.cameras``): ``camera_network``'s (each run camera in it, with the plant camera's image size),
    else the plant's design cameras. Raises RunConfigError naming the file and the camera."""
    from cabletrack.camera import cameras_from_plant, read_camera_network
    from cabletrack.camera.io import CameraFileError

    names = list(cameras if cameras is not None else cfg.cameras)
    design = {c.name: c for c in cameras_from_plant(plant)}
    if cfg.camera_network is None:
        return [design[n] for n in names]
    try:
        found = {c.name: c for c in read_camera_network(cfg.camera_network)}
    except CameraFileError as err:
        raise RunConfigError(f"camera_network = {cfg.camera_network!r}: {err}") from None
    missing = [n for n in names if n not in found]
    if missing:
        raise RunConfigError(f"camera_network = {cfg.camera_network!r}: no calibration of camera(s) {missing} (it has "
                             f"{sorted(found)}); calibrate them, or leave them out of `cameras`")
    for n in names:
        c, d = found[n], design[n]
        if (c.width, c.height) != (d.width, d.height):
            raise RunConfigError(f"camera_network = {cfg.camera_network!r}: camera {n!r} is {c.width} x {c.height} px "
                                 f"there, the plant's {n!r} {d.width} x {d.height} px: another camera's calibration?")
    return [found[n] for n in names]


def default_config(plant: str, backend: Literal["twin", "replay"] = "twin", *, start_utc=None, end_utc=None,
                   replay_frames=None, replay_weather=None, speed: float | str = 1.0) -> RunConfig:
    """The configuration of ``cabletrack run --plant P --backend B``: every default of the schema.
    ``twin``: frames, drives and weather of the twin (from ``start_utc``, default now); ``replay``: frames from
    ``replay_frames``, no drives, weather from ``replay_weather`` if given (else the twin's)."""
    if backend == "twin":
        b = {"frames": "twin", "drives": "twin", "weather": "twin"}
    elif backend == "replay":
        b = {"frames": "replay", "drives": "none", "weather": "replay" if replay_weather else "twin"}
    else:
        raise RunConfigError(f"backend {backend!r}: expected 'twin' or 'replay' (cameras over GigE Vision and drives "
                             f"over CANopen are set in a run.toml: --config, docs/hil.md)")
    data = {"plant": plant, "speed": speed, "backend": b,
            "replay": {k: v for k, v in (("frames", replay_frames), ("weather", replay_weather)) if v is not None}}
    data.update({k: v for k, v in (("start_utc", start_utc), ("end_utc", end_utc)) if v is not None})
    return run_config_from_dict(data, f"--plant {plant} --backend {backend}")

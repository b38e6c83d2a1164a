"""`cabletrack run`: the live tracker (the runtime's cycle) against its backends.

``cabletrack run --plant P --backend twin [--start ISO --hours H --speed S --telemetry out/run.db]``
or ``cabletrack run --config run.toml`` (the options given beside it override the file). Everything
is checked (configuration, plant, cameras, backends, the telemetry file) before the first cycle;
SIGTERM and SIGINT bring the receiver to the configured safe state (``states.safe_state``), close the
telemetry database and exit 0.
"""

from __future__ import annotations

import datetime as _dt
import json as _json
import signal
from pathlib import Path

import typer

from .common import console, fail, print_json


def _speed(text: str | None):
    """'max' or '0' -> 'max'; a number > 0 -> float; None -> None."""
    if text is None:
        return None
    if text.strip().lower() in ("max", "0", "0.0"):
        return "max"
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"--speed must be a number > 0 (1 is real time) or max (0), got {text!r}") from None
    if not v > 0:
        raise ValueError(f"--speed must be a number > 0 (1 is real time) or max (0), got {text!r}")
    return v


def _config(config: Path | None, plant: str | None, backend: str, start: str | None, hours: float | None,
            speed: str | None, telemetry: Path | None, frame_rate_hz: float | None):
    """The resolved (RunConfig, Plant): the file or the defaults, the options over them."""
    from cabletrack.runtime.backends import parse_utc
    from cabletrack.runtime.config import default_config, load_run_config, resolve, run_config_from_dict

    if (config is None) == (plant is None):
        raise ValueError("give either --config run.toml or --plant P (with --backend)")
    cfg = load_run_config(config) if config is not None else default_config(plant, backend)
    data = cfg.model_dump(mode="json", exclude_none=True)
    if start is not None:
        data["start_utc"] = parse_utc(start, "--start").isoformat()
    if data.get("start_utc") is None and cfg.backend.frames in ("twin", "gige"):
        data["start_utc"] = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    if hours is not None:
        if not hours > 0:
            raise ValueError(f"--hours must be > 0, got {hours}")
        data["end_utc"] = (_dt.datetime.fromisoformat(data["start_utc"]) + _dt.timedelta(hours=hours)).isoformat()
    elif data.get("end_utc") is None and cfg.backend.frames == "twin":
        data["end_utc"] = (_dt.datetime.fromisoformat(data["start_utc"]) + _dt.timedelta(hours=1)).isoformat()
    if (s := _speed(speed)) is not None:
        data["speed"] = s
    if telemetry is not None:
        data.setdefault("telemetry", {})["path"] = str(telemetry)
    if frame_rate_hz is not None:
        data.setdefault("rates", {})["frame_rate_hz"] = frame_rate_hz
    cfg = run_config_from_dict(data, str(config) if config else f"--plant {plant} --backend {backend}")
    return resolve(cfg)


def register(app: typer.Typer) -> None:
    @app.command("run")
    def run(config: Path = typer.Option(None, "--config", help="The run configuration (run.toml)."),
            plant: str = typer.Option(None, "--plant", help="A preset name or a plant TOML file (without --config)."),
            backend: str = typer.Option("twin", "--backend", help="twin (the digital twin); replay needs --config."),
            start: str = typer.Option(None, "--start", help="Start time, ISO-8601 with its offset (twin: default now)."),
            hours: float = typer.Option(None, "--hours", help="Duration [h] (twin: default 1)."),
            speed: str = typer.Option(None, "--speed", help="1: real time; > 1 faster; max or 0: as fast as possible."),
            telemetry: Path = typer.Option(None, "--telemetry", help="The telemetry database (SQLite)."),
            frame_rate_hz: float = typer.Option(None, "--frame-rate", help="The cameras' frame rate [Hz]."),
            seed: int = typer.Option(0, "--seed", help="The twin's seed (as `simulate --seed`)."),
            kinematics: str = typer.Option("catenary", "--kinematics", help="catenary | straight (twin and controller)."),
            json: bool = typer.Option(False, "--json", help="Machine-readable outcome.")) -> None:
        """The live tracker: frames -> pose -> states -> controller -> drives -> telemetry, per control period."""
        from cabletrack.runtime.backends import make_clock
        from cabletrack.runtime.config import RunConfigError
        from cabletrack.runtime.cycle import Backends, Cycle
        from cabletrack.runtime.telemetry import TelemetryError, TelemetryWriter

        try:
            cfg, plt = _config(config, plant, backend, start, hours, speed, telemetry, frame_rate_hz)
            if cfg.backend.frames == "gige" and cfg.backend.drives not in ("none", "canopen"):
                raise RunConfigError(f"backend.drives = {cfg.backend.drives!r} with backend.frames = 'gige': the "
                                     "cameras do not see the twin's receiver; use drives = 'none' (measuring) or "
                                     "the drives of the plant the cameras see")
            if cfg.backend.frames not in ("twin", "gige") or (cfg.backend.frames == "twin" and cfg.backend.drives != "twin"):
                raise RunConfigError(f"backend.frames = {cfg.backend.frames!r}, drives = {cfg.backend.drives!r}: "
                                     "this cabletrack runs the twin backends only (frames, drives: twin)")
            if kinematics not in ("catenary", "straight"):
                raise ValueError(f"--kinematics must be catenary or straight, got {kinematics!r}")
            clock = make_clock(cfg.speed, cfg.start_utc)
            from cabletrack.runtime.twin import twin_backends

            frames, drives, weather, world = twin_backends(cfg, plt, clock, seed=seed, kinematics=kinematics)
            truth = world.truth
            if cfg.backend.frames == "gige":  # the cameras (and drives) of a plant, or of `twin serve`
                from cabletrack.runtime.gige import gige_frames
                from cabletrack.runtime.twin_serve import TruthReader

                frames.close()
                frames, drives = gige_frames(cfg, plt, clock), None
                truth = TruthReader(cfg.gige.twin_truth, plt) if cfg.gige.twin_truth else None
                if cfg.backend.drives == "canopen":
                    from cabletrack.runtime.canopen import CiA402Drives

                    drives = CiA402Drives(cfg.canopen, plt, clock)
            if cfg.backend.weather != "twin":
                from cabletrack.runtime.backends import ReplayWeather

                weather = ReplayWeather(cfg.replay.weather)
            path = Path(cfg.telemetry.path)
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = TelemetryWriter(path, cables=drives.cables if drives is not None else tuple(c.name for c in plt.cables), batch=cfg.telemetry.batch,
                                     synchronous=cfg.telemetry.synchronous, command="cabletrack run",
                                     settings={"config": cfg.model_dump(mode="json"), "seed": seed,
                                               "kinematics": kinematics}, inputs=[cfg.plant])
        except (RunConfigError, TelemetryError, ValueError) as err:
            fail(str(err))
        cycle = Cycle(cfg, plt, Backends(frames, drives, weather, clock, truth), writer, kinematics=kinematics)
        previous = {}

        def _stop(signum, _frame):
            cycle.request_stop(signal.Signals(signum).name)

        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, _stop)
        try:
            out = cycle.run()
            if hasattr(frames, "stats"):  # the cameras' frame and packet counts (GigE Vision), one event
                from cabletrack.runtime.states import Event

                st = cycle.machine.state.value
                traffic = {**frames.stats(), **({"can": drives.traffic()} if hasattr(drives, "traffic") else {})}
                writer.write_event(Event(cycle.last_time, "traffic", st, st, _json.dumps(traffic, default=str)))
        finally:
            for sig, h in previous.items():
                signal.signal(sig, h)
            frames.close()
            if drives is not None:
                drives.close()
            writer.close()
        res = {"telemetry": str(path), "cycles": out.cycles, "state": out.state, "stopped": out.stopped,
               "run_s": out.run_s, "wall_s": round(out.wall_s, 3), "speed": out.speed}
        if json:
            print_json(res)
        else:
            console.print(f"{out.cycles} cycles, {out.run_s:.0f} s of run time in {out.wall_s:.1f} s "
                          f"({out.speed:.1f}x real time); last state {out.state}"
                          f"{' (stopped: safe state)' if out.stopped else ''}; telemetry {path}")

"""`cabletrack run`: the live tracker (the runtime's cycle) against its backends.

``cabletrack run --plant P --backend twin [--start ISO --hours H --speed S --telemetry out/run.db]``
or ``cabletrack run --config run.toml`` (the options given beside it override the file). Everything
is checked (configuration, plant, cameras, backends, the telemetry file) before the first cycle;
SIGTERM and SIGINT bring the receiver to the configured safe state (``states.safe_state``), close the
telemetry database and exit 0.
"""

from __future__ import annotations

import datetime as _dt
import signal
from pathlib import Path

import typer

from .common import console, err_console, fail, print_json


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
    if data.get("start_utc") is None and cfg.backend.frames == "twin":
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
            json: bool = typer.Option(False, "--json", help="Machine-readable outcome."),
            web_port: int = typer.Option(None, "--web-port", help="The operator's page's port (0: any free one; see docs/web.md)."),
            no_web: bool = typer.Option(False, "--no-web", help="Do not serve the operator's page.")) -> None:
        """The live tracker: frames -> pose -> states -> controller -> drives -> telemetry, per control period."""
        from cabletrack.runtime.backends import make_clock
        from cabletrack.runtime.config import RunConfigError
        from cabletrack.runtime.cycle import Backends, Cycle
        from cabletrack.runtime.opcua.server import start_for_run
        from cabletrack.runtime.operator import OperatorChannel
        from cabletrack.runtime.status import StatusBoard
        from cabletrack.runtime.telemetry import TelemetryError, TelemetryWriter

        operator, status, opcua, page = OperatorChannel(), StatusBoard(), None, None
        try:
            cfg, plt = _config(config, plant, backend, start, hours, speed, telemetry, frame_rate_hz)
            if cfg.backend.frames != "twin" or cfg.backend.drives != "twin":
                raise RunConfigError(f"backend.frames = {cfg.backend.frames!r}, drives = {cfg.backend.drives!r}: "
                                     "this cabletrack runs the twin backends only (frames, drives: twin)")
            if kinematics not in ("catenary", "straight"):
                raise ValueError(f"--kinematics must be catenary or straight, got {kinematics!r}")
            clock = make_clock(cfg.speed, cfg.start_utc)
            from cabletrack.runtime.twin import twin_backends

            frames, drives, weather, world = twin_backends(cfg, plt, clock, seed=seed, kinematics=kinematics)
            if cfg.backend.weather != "twin":
                from cabletrack.runtime.backends import ReplayWeather

                weather = ReplayWeather(cfg.replay.weather)
            opcua = start_for_run(cfg, operator, status, cables=drives.cables)  # before the first cycle; None: off
            if cfg.web.enabled and not no_web:  # the operator's page, up before the first cycle (and any file)
                from cabletrack.web.service import start_live
                from cabletrack.web.views import ViewTap

                web = cfg.web if web_port is None else cfg.web.model_copy(update={"port": web_port})
                page = start_live(web, plt, status, operator, kinematics=kinematics)
                frames = ViewTap(frames, status, plt)
                err_console.print(f"operator's page: {page.url}", highlight=False)
            path = Path(cfg.telemetry.path)
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = TelemetryWriter(path, cables=drives.cables, batch=cfg.telemetry.batch,
                                     synchronous=cfg.telemetry.synchronous, command="cabletrack run",
                                     settings={"config": cfg.model_dump(mode="json"), "seed": seed,
                                               "kinematics": kinematics}, inputs=[cfg.plant])
        except (RunConfigError, TelemetryError, ValueError, RuntimeError) as err:  # RuntimeError: the page's WebError
            for server in (opcua, page):
                if server is not None:
                    server.stop()
            fail(str(err))
        cycle = Cycle(cfg, plt, Backends(frames, drives, weather, clock, world.truth), writer, kinematics=kinematics,
                      operator=operator, status=status)
        previous = {}

        def _stop(signum, _frame):
            cycle.request_stop(signal.Signals(signum).name)

        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, _stop)
        try:
            out = cycle.run()
        finally:
            for sig, h in previous.items():
                signal.signal(sig, h)
            if opcua is not None:  # after the safe state: clients saw it
                opcua.stop()
            frames.close()
            drives.close()
            writer.close()
            if page is not None:  # after the safe state: the page shows it to the end
                page.stop()
        res = {"telemetry": str(path), "cycles": out.cycles, "state": out.state, "stopped": out.stopped,
               "run_s": out.run_s, "wall_s": round(out.wall_s, 3), "speed": out.speed}
        if json:
            print_json(res)
        else:
            console.print(f"{out.cycles} cycles, {out.run_s:.0f} s of run time in {out.wall_s:.1f} s "
                          f"({out.speed:.1f}x real time); last state {out.state}"
                          f"{' (stopped: safe state)' if out.stopped else ''}; telemetry {path}")

"""`cabletrack run`: the live tracker (the runtime's cycle) against its backends.

``cabletrack run --plant P --backend twin [--start ISO --hours H --speed S --telemetry out/run.db]``
or ``cabletrack run --config run.toml`` (the options given beside it override the file; there
``backend.frames = "replay"`` replays a recording). Everything is checked (configuration, plant,
cameras, backends, the recording, the telemetry file) before the first cycle; SIGTERM and SIGINT
bring the receiver to the configured safe state (``states.safe_state``), close the telemetry
database and exit 0. A telemetry database that holds cycles already is resumed (``runtime.resume``):
a restart after a crash continues the run, the twin's plant from its state beside the database.
"""

from __future__ import annotations

import datetime as _dt
import json as _json
import signal
from pathlib import Path

import typer

from .common import console, err_console, fail, fail_bad, print_json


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
            speed: str | None, telemetry: Path | None, frame_rate_hz: float | None,
            identify_online: str | None = None, model: Path | None = None):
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
        if data.get("start_utc") is None:
            raise ValueError("--hours needs a start: give --start (or start_utc in the file)")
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
    if identify_online is not None:
        from .quantities import duration_seconds

        data.setdefault("identification", {})["every_s"] = duration_seconds(identify_online, "--identify-online",
                                                                            minimum_s=60.0)
    if model is not None:
        data.setdefault("identification", {})["model"] = str(model)
    cfg = run_config_from_dict(data, str(config) if config else f"--plant {plant} --backend {backend}")
    return resolve(cfg)


def _servers(cfg, plt, operator, status, kinematics: str, web_port, no_web: bool) -> tuple:
    """The front ends, up before any file is made (a port in use is an error before the service
    starts): (the OPC UA server or None, the operator's page or None). Raises ValueError or
    RuntimeError (the page's WebError) naming what is wrong; nothing is left running then."""
    from cabletrack.runtime.opcua.server import start_for_run

    opcua = start_for_run(cfg, operator, status, cables=[c.name for c in plt.cables])  # None: off
    page = None
    if cfg.web.enabled and not no_web:
        from cabletrack.web.service import start_live

        web = cfg.web if web_port is None else cfg.web.model_copy(update={"port": web_port})
        try:
            page = start_live(web, plt, status, operator, kinematics=kinematics)
        except BaseException:
            if opcua is not None:
                opcua.stop()
            raise
        err_console.print(f"operator's page: {page.url}", highlight=False)
    return opcua, page


def _service(cfg, plt, seed: int, kinematics: str, *, operator=None, status=None, views: bool = False) -> dict:
    """Everything the run needs, checked and built before the first cycle: the telemetry file (made
    or resumed), the clock, the backends and the cycle (with the front ends' operator channel and
    status board; views: the page's camera thumbnails are tapped from the frames). Returns a dict
    (path, writer, cycle; cycle None when the run recorded in the file is over: done, state). Raises
    RunConfigError, TelemetryError, OutputError or ValueError naming what is wrong; nothing is left
    open then."""
    from cabletrack.runtime.backends import ReplayWeather, make_clock, replay_frames
    from cabletrack.runtime.config import RunConfigError
    from cabletrack.runtime.cycle import Backends, Cycle
    from cabletrack.runtime.resume import restore_model, resume_cycle, resume_time
    from cabletrack.runtime.telemetry import TelemetryWriter

    from .outputs import check_output

    if cfg.backend.frames == "gige" and cfg.backend.drives not in ("none", "canopen"):
        raise RunConfigError(f"backend.drives = {cfg.backend.drives!r} with backend.frames = 'gige': the cameras do "
                             "not see the twin's receiver; use drives = 'none' (measuring) or 'canopen' (the drives "
                             "of the plant the cameras see)")
    if cfg.backend.drives == "canopen" and cfg.backend.frames != "gige":
        raise RunConfigError(f"backend.drives = 'canopen' with backend.frames = {cfg.backend.frames!r}: the twin's "
                             "cameras see the twin's winches, not the drives on the bus; use frames = 'gige' "
                             "(a plant, or `cabletrack twin serve`)")
    replay = cfg.backend.frames == "replay"
    frames = None
    if replay:  # the recording is read (and checked) first: its start is the run's default start
        frames = replay_frames(cfg.replay.frames, cameras=cfg.cameras, timestamps=cfg.replay.timestamps)
        missing = [c for c in cfg.cameras if c not in frames.cameras]
        if missing:
            raise RunConfigError(f"replay.frames = {cfg.replay.frames!r}: no frames of camera(s) {missing}")
        if cfg.start_utc is None:
            if frames.start is None:
                raise RunConfigError(f"replay.frames = {cfg.replay.frames!r}: the recording holds no frames")
            cfg = cfg.model_copy(update={"start_utc": frames.start})
    weather = ReplayWeather(cfg.replay.weather) if cfg.backend.weather == "replay" else None
    path = check_output(cfg.telemetry.path, "telemetry.path")
    from cabletrack.runtime.twin import twin_state_path

    state_path = twin_state_path(path) if cfg.backend.drives == "twin" else None
    if state_path is not None:
        check_output(state_path, "telemetry.path (the twin's plant state beside it)")
    created = not path.exists()
    writer = TelemetryWriter(path, cables=[c.name for c in plt.cables] if cfg.backend.drives != "none" else (),
                             batch=cfg.telemetry.batch, synchronous=cfg.telemetry.synchronous,
                             command="cabletrack run", inputs=[cfg.plant],
                             settings={"config": cfg.model_dump(mode="json"), "seed": seed, "kinematics": kinematics})
    try:
        period = float(cfg.rates.control_period_s)
        last = writer.last_cycle()
        t0 = cfg.start_utc
        if last is not None:
            _, t0 = resume_time(cfg.start_utc, period, last["time_utc"])
            if cfg.end_utc is not None and t0 > cfg.end_utc:
                return {"path": path, "writer": writer, "cycle": None, "state": last["state"],
                        "done": f"its last cycle at {last['time_utc'].isoformat()}, the end {cfg.end_utc.isoformat()}"}
        clock = make_clock(cfg.speed, t0)
        truth = drives = None
        if cfg.backend.frames == "gige":  # the cameras (and drives) of a plant, or of `twin serve`
            from cabletrack.runtime.gige import gige_frames
            from cabletrack.runtime.twin_serve import TruthReader

            frames = gige_frames(cfg, plt, clock)
            truth = TruthReader(cfg.gige.twin_truth, plt) if cfg.gige.twin_truth else None
            if cfg.backend.drives == "canopen":
                from cabletrack.runtime.canopen import CiA402Drives, DriveResetChannel

                drives = CiA402Drives(cfg.canopen, plt, clock)
                if operator is not None:  # an operator reset is the drives' fault reset too
                    operator = DriveResetChannel(operator, drives)
            if cfg.backend.weather == "twin":  # the twin's anemometer beside real (or served) cameras
                from cabletrack.runtime.twin import twin_backends

                twin_frames_, _, weather, _ = twin_backends(cfg, plt, clock, seed=seed, kinematics=kinematics)
                twin_frames_.close()
        elif not replay:
            from cabletrack.runtime.twin import twin_backends

            frames, drives, twin_weather, world = twin_backends(cfg, plt, clock, seed=seed, kinematics=kinematics,
                                                                state_path=state_path, from_time=t0)
            truth = world.truth
            weather = twin_weather if cfg.backend.weather == "twin" else weather
            if cfg.backend.drives == "none":
                drives = None
            elif last is not None:
                drives.restore()  # the plant went on while the service was down: its state, if kept
        if views:
            from cabletrack.web.views import ViewTap

            frames = ViewTap(frames, status, plt)
        cycle = Cycle(cfg, plt, Backends(frames, drives, weather, clock, truth), writer, kinematics=kinematics,
                      operator=operator, status=status)
        if last is not None:
            restored = restore_model(cycle, writer.last_model(), t0)  # first: the drums are read through it
            writer.event(resume_cycle(cycle, last, run=writer.run), cycle=int(last["cycle"]))
            if restored is not None:
                writer.event(restored, cycle=int(last["cycle"]))
        return {"path": path, "writer": writer, "cycle": cycle}
    except BaseException:
        writer.close()
        if created:  # a service that did not start leaves no file behind
            for p in (path, Path(f"{path}-wal"), Path(f"{path}-shm")):
                p.unlink(missing_ok=True)
        raise


def _traffic_event(cycle, writer) -> None:
    """The cameras' frame and packet counts (GigE Vision) and the CAN traffic, as one event at the end."""
    from cabletrack.runtime.states import Event

    frames, drives = cycle.b.frames, cycle.b.drives  # (the page's ViewTap forwards stats to its source)
    if not hasattr(frames, "stats"):
        return
    st = cycle.machine.state.value
    traffic = {**frames.stats(), **({"can": drives.traffic()} if hasattr(drives, "traffic") else {})}
    writer.write_event(Event(cycle.last_time, "traffic", st, st, _json.dumps(traffic, default=str)))


def register(app: typer.Typer) -> None:
    @app.command("run")
    def run(config: Path = typer.Option(None, "--config", help="The run configuration (run.toml)."),
            plant: str = typer.Option(None, "--plant", help="A preset name or a plant TOML file (without --config)."),
            backend: str = typer.Option("twin", "--backend", help="twin (the digital twin); a replay needs --config (backend.frames = \"replay\")."),
            start: str = typer.Option(None, "--start", help="Start time, ISO-8601 with its offset (twin: default now)."),
            hours: float = typer.Option(None, "--hours", help="Duration [h] (twin: default 1)."),
            speed: str = typer.Option(None, "--speed", help="1: real time; > 1 faster; max or 0: as fast as possible."),
            telemetry: Path = typer.Option(None, "--telemetry", help="The telemetry database (SQLite)."),
            frame_rate_hz: float = typer.Option(None, "--frame-rate", help="The cameras' frame rate [Hz]."),
            seed: int = typer.Option(0, "--seed", help="The twin's seed (as `simulate --seed`)."),
            kinematics: str = typer.Option("catenary", "--kinematics", help="catenary | straight (twin and controller)."),
            json: bool = typer.Option(False, "--json", help="Machine-readable outcome."),
            web_port: int = typer.Option(None, "--web-port", help="The operator's page's port (0: any free one; see docs/web.md)."),
            no_web: bool = typer.Option(False, "--no-web", help="Do not serve the operator's page."),
            identify_online: str = typer.Option(None, "--identify-online", help="Identify the robot from its own "
                                                "tracking every this much of it (1h; in a child process) and take "
                                                "the identified model when it fits better ([identification])."),
            model: Path = typer.Option(None, "--model", help="The controller's model: the robot identified in this "
                                       "file (`cabletrack cdpr identify -o id.json`) instead of the plant file's "
                                       "([identification] model).")) -> None:
        """The live tracker: frames -> pose -> states -> controller -> drives -> telemetry, per control period.
        On an existing telemetry database it resumes the run recorded there (a restart)."""
        from cabletrack.runtime.config import RunConfigError
        from cabletrack.runtime.operator import OperatorChannel
        from cabletrack.runtime.status import StatusBoard
        from cabletrack.runtime.telemetry import TelemetryError

        from .outputs import OutputError

        operator, status, servers = OperatorChannel(), StatusBoard(), (None, None)

        def stop_servers():
            for server in servers:
                if server is not None:
                    server.stop()

        cfg = None
        try:
            cfg, plt = _config(config, plant, backend, start, hours, speed, telemetry, frame_rate_hz, identify_online,
                               model)
            if kinematics not in ("catenary", "straight"):
                raise ValueError(f"--kinematics must be catenary or straight, got {kinematics!r}")
            servers = _servers(cfg, plt, operator, status, kinematics, web_port, no_web)
            svc = _service(cfg, plt, seed, kinematics, operator=operator, status=status, views=servers[1] is not None)
        except OutputError as err:
            stop_servers()
            fail_bad(err)
        except TelemetryError as err:
            stop_servers()
            fail(str(err), key="telemetry.path" if telemetry is None else "--telemetry",
                 value=telemetry if telemetry is not None else (cfg.telemetry.path if cfg is not None else None),
                 expected="a new file, or a telemetry database of this run written by cabletrack")
        except (RunConfigError, ValueError, RuntimeError) as err:  # RuntimeError: the page's WebError
            stop_servers()
            fail(str(err))
        path, writer, cycle = svc["path"], svc["writer"], svc["cycle"]
        if cycle is None:  # the run recorded there is over
            stop_servers()
            writer.close()
            msg = f"{path}: its run already reached its end ({svc['done']}); nothing to resume"
            print_json({"telemetry": str(path), "cycles": 0, "state": svc["state"], "stopped": False,
                        "resumed": True, "message": msg}) if json else console.print(msg)
            return
        previous = {}

        def _stop(signum, _frame):
            cycle.request_stop(signal.Signals(signum).name)

        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, _stop)
        try:
            out = cycle.run()
            _traffic_event(cycle, writer)
        finally:
            for sig, h in previous.items():
                signal.signal(sig, h)
            for b in (cycle.b.frames, cycle.b.drives):
                if b is not None:
                    b.close()
            writer.close()
            stop_servers()  # after the safe state: OPC UA clients and the page saw it
        res = {"telemetry": str(path), "cycles": out.cycles, "state": out.state, "stopped": out.stopped,
               "resumed": cycle.resumed, "run_s": out.run_s, "wall_s": round(out.wall_s, 3), "speed": out.speed}
        if json:
            print_json(res)
        else:
            console.print(f"{out.cycles} cycles, {out.run_s:.0f} s of run time in {out.wall_s:.1f} s "
                          f"({out.speed:.1f}x real time); last state {out.state}"
                          f"{' (stopped: safe state)' if out.stopped else ''}; telemetry {path}"
                          f"{' (resumed)' if cycle.resumed else ''}")

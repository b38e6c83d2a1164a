"""`cabletrack simulate`: a day of closed-loop tracking on the digital twin, with its report."""

from __future__ import annotations

import re
from pathlib import Path

import typer

from cabletrack.exchange.atomic import write_json
from cabletrack.exchange.provenance import provenance

from .common import console, err_console, fail, load_plant_or_exit, parsed, print_json, warn, _jsonable
from .outputs import output_folder
from .progress import progress
from .quantities import duration_seconds


def parse_step(step: str) -> float:
    """'5s', '30s', '1min' -> seconds [s] (cli.quantities.duration_seconds: a bare number has no unit and is
    refused). Raises ValueError (a cli.quantities.BadValue) naming the value and what was expected."""
    return duration_seconds(step, "--step", maximum_s=3600.0)


def run_simulation(plant, date: str, *, step_s: float, mode: str, seed: int, open_loop: bool, out: Path,
                   faults: bool = False, wind_m_s: float = 5.0, start=None, duration_s=None,
                   show_progress: bool = True, kinematics: str = "catenary", plant_source: str | None = None,
                   towers: str = "rigid", nominal_towers: str | None = None, excitation=None,
                   calibration=None, calibration_source: str | None = None,
                   identify_online_s: float | None = None, model_file: Path | None = None) -> dict:
    """Run the closed loop (and the open loop on the same seed), write summary.json and report.html.

    ``plant_source`` (the preset's name or the TOML file) goes into the summary's provenance;
    ``identify_online_s``: identify the robot from each loop's own tracking every this much of it
    and swap the identified model in (control.online_identification), or None.
    ``model_file``: a ``cdpr identify -o`` file whose identified model the controller of both loops
    starts from instead of the plant file's (``control.nominal.identified_model_from_file``).
    Returns the summary dict. A run that fails half way keeps what it wrote (summary.json is written
    after the closed loop, again after the open loop, then the report). When ``out`` already holds a
    finished run, this one is written beside it (``<out>.partial``) and moved in only once it has
    finished: an interrupted or failed run never replaces a finished one (``summary["kept_previous"]``
    then names the folder that holds the partial run)."""
    from cabletrack.control.online_identification import OnlineIdentificationConfig
    from cabletrack.sim.run_folder import arrays_file, save_arrays
    from cabletrack.sim.runner import run_day
    from cabletrack.sim.twin import WindSpec

    final, out = out, _work_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    wind = WindSpec(mean_m_s=wind_m_s)
    summary: dict = {"inputs": {"plant": plant.name, "date": date, "step_s": step_s, "mode": mode, "seed": seed,
                                "open_loop_alongside": open_loop, "faults": faults, "wind_mean_m_s": wind_m_s,
                                "kinematics": kinematics}}
    if towers != "rigid" or nominal_towers not in (None, "rigid"):  # the default run's inputs stay as they were
        summary["inputs"]["towers"] = {"true": towers, "nominal": nominal_towers or towers}
    online = None
    if identify_online_s is not None:
        online = OnlineIdentificationConfig(every_s=identify_online_s)
        summary["inputs"]["identify_online_s"] = identify_online_s
    controller_model = ident = None
    if model_file is not None:
        from cabletrack.control.nominal import home_lengths, identified_model_from_file

        # homed as the twin's winches are (at the stow pose, with the true towers' kind)
        controller_model, f = identified_model_from_file(plant, model_file,
                                                         home_lengths_m=home_lengths(plant, kinematics, towers=towers))
        ident = f.identification
        summary["inputs"]["controller_model"] = {"file": str(model_file), "kinematics": f.kinematics,
                                                 "towers": f.towers}
    if excitation is not None:
        from dataclasses import asdict

        summary["inputs"]["excite_tensions"] = asdict(excitation)
    if calibration is not None:
        summary["inputs"]["calibration"] = {"file": calibration_source, "poses": len(calibration.T_W_R),
                                            "hold_s": calibration.hold_s}
    summary["provenance"] = provenance(settings={**summary["inputs"], "start": None if start is None else str(start),
                                                 "duration_s": duration_s},
                                       inputs=[plant_source or plant.name] + ([calibration_source] if calibration_source else [])
                                       + ([str(model_file)] if model_file is not None else []))
    runs = [("closed", True)] + ([("open", False)] if open_loop else [])
    results = {}
    for name, closed in runs:
        with progress(f"{name} loop (steps)", enabled=show_progress) as cb:
            r = run_day(plant, date, step_s=step_s, mode=mode, seed=seed, closed_loop=closed, wind=wind,
                        faults="default" if faults else None, start=start, duration_s=duration_s, progress=cb,
                        kinematics=kinematics, towers=towers, nominal_towers=nominal_towers, excitation=excitation,
                        calibration=calibration, online_identification=online, controller_model=controller_model,
                        controller_identification=ident)
            results[name] = r
            save_arrays(arrays_file(out, name), r)
            interrupted = not r.finished and any("KeyboardInterrupt" in e.message for e in r.events
                                                 if e.kind == "run-stopped")
            s = r.summary()
            if name == "closed":
                summary.update(s)
                summary["settings"] = r.settings
                summary["twin"] = r.twin
                summary["events"] = [{"t_s": e.t_s, "kind": e.kind, "message": e.message} for e in r.events]
            else:
                summary["open_loop"] = s
                summary["open_loop_events"] = [{"t_s": e.t_s, "kind": e.kind, "message": e.message} for e in r.events]
            if interrupted and name == "closed" and open_loop:
                summary["open_loop_skipped"] = "interrupted (Ctrl-C) during the closed loop"
            write_json(out / "summary.json", _jsonable(summary))
            if interrupted:  # Ctrl-C ends the whole command, not only the loop it arrived in
                break
    _write_page(out / "report.html", plant, results, summary)
    finished = all(r.finished for r in results.values()) and len(results) == len(runs)
    if out != final and finished:
        _move_in(out, final)
        out = final
    elif out != final:
        summary["kept_previous"] = f"{final} holds a finished run, kept; this unfinished one is in {out}"
    summary["report"] = str(out / "report.html")
    write_json(out / "summary.json", _jsonable(summary))
    return summary


def _finished_run(folder: Path) -> bool:
    import json

    try:
        return bool(json.loads((folder / "summary.json").read_text()).get("finished"))
    except (OSError, ValueError, AttributeError):
        return False


def _work_folder(out: Path) -> Path:
    """Where this run writes: ``out``, or ``<out>.partial`` (emptied) when ``out`` holds a finished run."""
    import shutil

    if not _finished_run(out):
        return out
    work = out.with_name(out.name + ".partial")
    if work.exists():
        shutil.rmtree(work)
    return work


def _move_in(work: Path, final: Path) -> None:
    """The finished run's files replace the previous run's, file by file (os.replace is atomic)."""
    import os

    for f in work.iterdir():
        os.replace(f, final / f.name)
    work.rmdir()


def _check_sun(p, date: str, t0, dur_s) -> None:
    """A clean exit before any work when the window has no trackable sun, naming the day's window."""
    import pandas as pd

    from cabletrack.optics import trajectory
    from cabletrack.sun import day_times

    day = day_times(date, p.site.timezone, "60s")
    _, a = trajectory(p, day, trackable_only=False)
    tz = p.site.timezone
    if a.trackable.any():
        first, last = day[a.trackable][0].tz_convert(tz), day[a.trackable][-1].tz_convert(tz)
        window = f"the sun is trackable on {date} from {first:%H:%M} to {last:%H:%M} ({tz})"
    else:
        window = f"the sun is never trackable at {p.name} on {date} (above {p.aim.min_elevation_deg:g} deg)"
    if t0 is None:
        if not a.trackable.any():
            fail(window, key="--date", value=date, expected="a day with a trackable sun")
        return
    times = pd.date_range(t0, t0 + pd.Timedelta(seconds=dur_s), freq="60s")
    _, w = trajectory(p, times, trackable_only=False)
    if not w.trackable.any():
        fail(f"--start {t0:%H:%M} for {dur_s / 3600:g} h: no trackable sun in that window; {window}",
             key="--start", value=f"{t0:%H:%M}", expected="a window with a trackable sun")


def _write_page(path: Path, plant, results: dict, summary: dict) -> None:
    """report.html: the operator's page of the simulated day, self-contained (cabletrack.web)."""
    from cabletrack.web.data import history_from_arrays
    from cabletrack.web.page import write_standalone
    from cabletrack.web.scene import scene_dict

    def arrays(r):
        return {**r.arrays, "times_utc": r.times.strftime("%Y-%m-%dT%H:%M:%SZ").to_numpy(dtype=str)}

    opened = results.get("open")
    history = history_from_arrays(arrays(results["closed"]), _jsonable(summary), plant, source=str(path.parent),
                                  opened=None if opened is None else arrays(opened))
    s = summary["inputs"]
    write_standalone(path, scene_dict(plant), history, title=f"cabletrack: {plant.name}, {s['date']}, {s['mode']} mode")


def print_summary(summary: dict) -> None:
    from rich.table import Table

    t = Table(title=f"{summary['inputs']['plant']} {summary['inputs']['date']}: tracking on the twin")
    t.add_column("figure")
    t.add_column("closed loop", justify="right")
    if "open_loop" in summary:
        t.add_column("open loop", justify="right")
    rows = [("position error p95 \\[mm]", "position_error_p95_m", 1e3), ("position error max \\[mm]", "position_error_max_m", 1e3),
            ("axis error p95 \\[mrad]", "axis_error_p95_rad", 1e3), ("measurement error p95 \\[mm]", "measurement_error_p95_m", 1e3),
            ("time within tolerance \\[%]", "time_within_tolerance_fraction", 100), ("steps", "steps", 1),
            ("wall time \\[s]", "wall_time_s", 1), ("faster than real time \\[x]", "realtime_factor", 1)]
    for label, key, sc in rows:
        cells = [label]
        for s in [summary] + ([summary["open_loop"]] if "open_loop" in summary else []):
            v = s.get(key)
            cells.append("n/a" if v is None or v != v else f"{v * sc:.1f}")
        t.add_row(*cells)
    console.print(t)
    console.print(f"events: {summary.get('n_events', 0)}; "
                  f"left the safe set: {summary.get('left_safe_set')}")
    console.print(f"report: {summary.get('report')}")


def simulate(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    date: str = typer.Option(..., "--date", help="Local day at the site, YYYY-MM-DD."),
    step: str = typer.Option("5s", "--step", help="Control period, with its unit: 5s (the controller's), 30s, 1min."),
    mode: str = typer.Option("fast", "--mode", help="Measurements: fast (projected LEDs) or images (rendered + detected)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the true plant's errors, the wind, the noise."),
    open_loop: bool = typer.Option(False, "--open-loop", help="Also run the open loop on the same seed, for comparison."),
    faults: bool = typer.Option(False, "--faults", help="Inject one fault of each kind (camera lost, gust, LED dead, bad poses)."),
    wind: float = typer.Option(5.0, "--wind", help="Mean wind speed [m/s], 0 to 80."),
    start: str | None = typer.Option(None, "--start", help="Start at this local time HH:MM instead of the day's window (with --hours)."),
    hours: float | None = typer.Option(None, "--hours", help="With --start: duration [h]."),
    kinematics: str = typer.Option("catenary", "--kinematics", help="Cable model of the controller and the true plant: catenary (default; cdpr's elastic catenary with sag and pulleys) or straight (cdpr's straight elastic cables with the same pulleys: ignores sag, which changes lengths by up to 0.4 m at mosaic-30m; several times faster)."),
    towers: str = typer.Option("rigid", "--towers", help="The true plant's towers: rigid (default) or compliant "
                               "(they lean under their cables, their stiffness off by up to 20 %; docs/cdpr.md)."),
    nominal_towers: str | None = typer.Option(None, "--nominal-towers", help="The controller's model of the towers: "
                                              "rigid or compliant (the plant file's stiffness); default as --towers."),
    identify_online: str | None = typer.Option(None, "--identify-online", help="Identify the robot from the "
                                               "run's own tracking every this much of it (with its unit: 1h, "
                                               "30min) and swap the identified model into the controller (both "
                                               "loops; docs/cdpr.md, online)."),
    excite_tensions: float = typer.Option(0.0, "--excite-tensions", help="Excite the tensions while tracking, for "
                                          "the self-calibration: the largest cable's change [N] as the tensions turn "
                                          "in the null space (the receiver's pose stays); 0: off (default). Within "
                                          "the cables' tension bounds, which clip it."),
    excite_period: str = typer.Option("10min", "--excite-period", help="With --excite-tensions: one turn of the "
                                      "excitation, with its unit: 10min, 600s."),
    calibration: Path | None = typer.Option(None, "--calibration", help="A calibration sweep (the poses of `cabletrack "
                                            "cdpr calibration-trajectory`) run just before the day's window."),
    model: Path | None = typer.Option(None, "--model", help="The controller's model: the robot identified in this "
                                      "file (`cabletrack cdpr identify -o id.json`) instead of the plant file's."),
    out: Path = typer.Option(..., "--out", help="Output folder: summary.json and report.html."),
    json: bool = typer.Option(False, "--json", help="Print summary.json's figures on stdout."),
) -> None:
    """Simulate a day of sun tracking on the digital twin (true plant with errors, wind, cameras) and
    write DIR/summary.json and a self-contained DIR/report.html."""
    import pandas as pd

    p = load_plant_or_exit(plant)
    if not p.has_cable_robot:
        fail(f"plant {p.name!r} has no cable robot: nothing to simulate")
    if mode not in ("fast", "images"):
        fail(f"--mode must be fast or images, got {mode!r}")
    if kinematics not in ("straight", "catenary"):
        fail(f"--kinematics must be straight or catenary, got {kinematics!r}")
    for key, v in (("--towers", towers), ("--nominal-towers", nominal_towers)):
        if v is not None and v not in ("rigid", "compliant"):
            fail(f"{key} must be rigid or compliant, got {v!r}", key=key, value=v, expected="rigid or compliant")
    step_s = parsed(parse_step, step)
    online_s = None if identify_online is None else parsed(
        lambda v: duration_seconds(v, "--identify-online", minimum_s=60.0), identify_online)
    if not 0 <= wind <= 80:
        fail(f"--wind {wind:g}: expected a mean wind speed of 0 to 80 m/s", key="--wind", value=wind,
             expected="0 to 80 m/s")
    import datetime

    try:
        if not re.fullmatch(r"\d{4}-\d{2}-\d{2}", date):
            raise ValueError(date)
        datetime.date.fromisoformat(date)
    except ValueError:
        fail(f"--date must be YYYY-MM-DD, got {date!r}")
    t0 = dur = None
    if start is not None:
        if hours is None or hours <= 0:
            fail("--start needs --hours > 0")
        try:
            t0 = pd.Timestamp(f"{date} {start}").tz_localize(p.site.timezone)
        except ValueError as err:
            fail(f"--start must be HH:MM, got {start!r} ({err})")
        dur = hours * 3600.0
    _check_sun(p, date, t0, dur)
    excitation = sweep = None
    if excite_tensions != 0:
        from cabletrack.control.controller import TensionExcitation

        period_s = parsed(duration_seconds, excite_period, "--excite-period", maximum_s=86400.0)
        try:
            excitation = TensionExcitation(amplitude_n=excite_tensions, period_s=period_s)
            excitation.check(p)
        except ValueError as err:
            fail(f"--excite-tensions {excite_tensions:g}: {err}", key="--excite-tensions", value=excite_tensions,
                 expected="a tension change [N] > 0, at most half the cables' tension range")
    if calibration is not None:
        from cabletrack.exchange.calibration_trajectory import read_trajectory
        from cabletrack.sim.runner import CalibrationSweep

        try:
            T_cal, hold_s, d = read_trajectory(calibration)
        except (OSError, ValueError) as err:
            fail(f"--calibration {calibration}: {err}", key="--calibration", value=calibration,
                 expected="a file of `cabletrack cdpr calibration-trajectory`")
        if d.get("plant") not in (None, p.name):
            fail(f"--calibration {calibration} is a sweep of {d.get('plant')!r}, not of {p.name!r}",
                 key="--calibration", value=calibration, expected=f"a sweep of {p.name}")
        sweep = CalibrationSweep(T_cal, hold_s)
    if model is not None:
        from cabletrack.cdpr.identification_file import read_identification

        try:
            read_identification(model, p)  # checked before any work
        except ValueError as err:
            fail(f"--model: {err}", key="--model", value=model, expected=f"a `cdpr identify -o` file of {p.name}")
    out = output_folder(out, "--out")
    if step_s > p.controller.step_s:
        warn(f"--step {step}: the controller's period is {p.controller.step_s:g} s; the figures at a longer step "
             "are not the controller's (coarser steps track worse)")
    try:
        summary = run_simulation(p, date, step_s=step_s, mode=mode, seed=seed, open_loop=open_loop, out=out,
                                 faults=faults, wind_m_s=wind, start=t0, duration_s=dur, show_progress=not json,
                                 kinematics=kinematics, plant_source=plant, towers=towers,
                                 nominal_towers=nominal_towers, excitation=excitation, calibration=sweep,
                                 calibration_source=None if calibration is None else str(calibration),
                                 identify_online_s=online_s, model_file=model)
    except ValueError as err:
        fail(str(err))
    except KeyboardInterrupt:  # before or between the loops (inside one, run_day keeps what it simulated)
        fail(f"interrupted (Ctrl-C); {out} holds what was written before", code=130)
    stopped = [e["message"] for e in summary.get("events", []) if e["kind"] == "run-stopped"]
    if json and not stopped:  # a stopped run's JSON is the error object alone (its figures are in summary.json)
        print_json({k: v for k, v in summary.items() if k not in ("events", "open_loop_events", "twin", "settings")})
    elif not json:
        print_summary(summary)
    if stopped:
        where = summary.get("kept_previous") or f"{out} holds what it simulated"
        fail(f"the run stopped before the end ({stopped[0]}); {where}", code=1)


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate)

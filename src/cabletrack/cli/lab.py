"""`cabletrack lab run`: the 1:15 bench's procedure (docs/lab.md): calibrate the fisheye network from
the wand and the surveyed frame, then measure the glowing tube at the tripod settings of the sun
path, and report measured against set poses (a table, a CSV and a PNG)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import typer
from rich.table import Table

from .common import BAD_INPUT, FAILED, console, fail, load_plant_or_exit, print_json, warn
from .outputs import output_folder

app = typer.Typer(help="The 1:15 lab bench: fisheye network calibration and the tube's pose.", no_args_is_help=True)

_COLUMNS = ("setting", "time", "set_azimuth_deg", "set_elevation_deg", "azimuth_deg", "elevation_deg",
            "axis_error_mrad", "axis_sigma_mrad", "centre_error_mm", "centre_sigma_mm", "nees", "ends_used",
            "cameras", "valid", "reason")


@app.command("run")
def run(
    plant: str = typer.Option("lab-1to15", "--plant", help="The bench's plant (its cameras are the nominal ones)."),
    recording: Path = typer.Option(None, "--recording", help="Folder of recorded images (layout in docs/lab.md); "
                                   "without it the twin renders the bench."),
    out: Path = typer.Option(None, "--out", help="Folder for result.json, poses.csv and poses.png."),
    write_recording: Path = typer.Option(None, "--write-recording", help="Also write the twin's frames in the "
                                         "recorded layout (a folder that --recording reads)."),
    wand_frames: int = typer.Option(150, "--wand-frames", min=10, help="Twin: positions of the wand's LED."),
    binning: int = typer.Option(1, "--binning", min=1, max=4, help="The wand's and targets' frames are n x n binned "
                                "(as recorded, or as the twin renders them)."),
    date: str = typer.Option("2026-06-21", "--date", help="Twin: the day of the sun path the tripod follows."),
    step: str = typer.Option("60min", "--step", help="Twin: the step between tripod settings along the day."),
    seed: int = typer.Option(0, "--seed", help="Twin: the bench's build errors and the noise."),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Calibrate the bench's cameras and measure the tube at every tripod setting."""
    from cabletrack.sim.lab import RecordedBench, RenderedBench, make_bench, run_bench, tripod_settings
    from cabletrack.sim.lab import write_recording as write_rec
    from cabletrack.camera import cameras_from_plant

    p = load_plant_or_exit(plant)
    if not p.cameras:
        fail(f"plant {p.name!r} has no cameras; the bench needs its nominal cameras", key="--plant", value=plant)
    out = output_folder(out, "--out", inputs=[recording] if recording else [])
    warnings: list = []
    try:
        if recording is not None:
            src = RecordedBench(recording, [c.name for c in p.cameras])
            survey = src.survey()
            nominal = cameras_from_plant(p)
            mode = "recorded"
        else:
            if not p.reference_targets:
                fail(f"plant {p.name!r} has no surveyed reference targets; the twin's bench needs them", key="--plant",
                     value=plant)
            try:
                settings = tripod_settings(p, date, step)
            except ValueError as err:
                fail(f"--date/--step: {err}", key="--step", value=step)
            bench = make_bench(p, seed=seed)
            src = RenderedBench(bench, n_wand=wand_frames, settings=settings, seed=seed, binning=binning)
            survey, nominal, mode = bench.survey, bench.nominal, "twin"
            if write_recording is not None:
                write_rec(output_folder(write_recording, "--write-recording"), src)
    except ValueError as err:
        fail(str(err), BAD_INPUT, key="--recording" if recording else "--plant")
    if not src.settings:
        fail("no tripod settings to measure (the sun path gives none on that day, or tube/settings.csv is empty)",
             key="--step" if recording is None else "--recording")
    res = run_bench(src, nominal, survey, length_m=p.receiver.length_m, diameter_m=p.receiver.diameter_m,
                    binning=binning)
    d = res.to_dict()
    d["mode"] = mode
    if mode == "twin":  # the twin knows the cameras' truth
        d["camera_centre_error_mm"] = {c.name: float(1e3 * ((c.centre_W - t.centre_W) ** 2).sum() ** 0.5)
                                       for c, t in zip(res.cameras, bench.true)}
    for msg in res.problems:
        warn(msg, warnings)
    d["warnings"] = warnings
    if out is not None:
        _write_outputs(out, d, res)
    if as_json:
        print_json(d)
    else:
        _print(d, res)
    if res.calibration is None:
        raise typer.Exit(FAILED)


def _write_outputs(out: Path, d: dict, res) -> None:
    from cabletrack.exchange.atomic import atomic_path
    from cabletrack.report.lab_plots import plot_lab_poses

    from .common import _jsonable

    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "result.json") as tmp:
        tmp.write_text(json.dumps(_jsonable(d), indent=2) + "\n")
    with atomic_path(out / "poses.csv") as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(_COLUMNS)
        for r in res.rows:
            w.writerow([" ".join(r[k]) if k == "cameras" else r.get(k, "") for k in _COLUMNS])
    if res.rows:
        plot_lab_poses(res.rows, out / "poses.png", res.agreement)


def _f(v, nd=3):
    return "" if v is None else f"{v:.{nd}f}"


def _print(d: dict, res) -> None:
    if res.calibration is None:
        console.print("[bold red]calibration failed[/]: " + "; ".join(res.problems))
        return
    t = Table(title=f"cameras ({d['mode']}): network rms {d['calibration']['rms_reprojection_px']:.3f} px, "
                    f"datum on {len(d['calibration']['datum'].get('targets', []))} surveyed targets")
    for c in ("camera", "centre x [m]", "y [m]", "z [m]", "survey n", "rms [px]", "rms [mm]") + (
            ("centre error [mm]",) if "camera_centre_error_mm" in d else ()):
        t.add_column(c, justify="right")
    for n, cen in d["calibration"]["centres_m"].items():
        pc = res.agreement.per_camera[n]
        row = [n, *(f"{v:.4f}" for v in cen), str(pc["n"]), _f(pc["rms_px"]), _f(pc["rms_mm"])]
        if "camera_centre_error_mm" in d:
            row.append(_f(d["camera_centre_error_mm"][n]))
        t.add_row(*row)
    console.print(t)
    t = Table(title="tube: measured against the set poses (sigma: predicted, 1 sigma)")
    for c in ("setting", "set az/el [deg]", "measured az/el [deg]", "axis err [mrad]", "sigma", "centre err [mm]",
              "sigma", "NEES", "cameras", "note"):
        t.add_column(c, justify="right" if c not in ("cameras", "note") else "left")
    for r in res.rows:
        if r["valid"]:
            t.add_row(r["setting"], f"{r['set_azimuth_deg']:.2f} / {r['set_elevation_deg']:.2f}",
                      f"{r['azimuth_deg']:.2f} / {r['elevation_deg']:.2f}", _f(r["axis_error_mrad"]),
                      _f(r["axis_sigma_mrad"]), _f(r["centre_error_mm"]), _f(r["centre_sigma_mm"]), _f(r["nees"], 1),
                      " ".join(r["cameras"]), "" if r["along_observable"] else "no end seen: position along free")
        else:
            t.add_row(r["setting"], f"{r['set_azimuth_deg']:.2f} / {r['set_elevation_deg']:.2f}", "", "", "", "", "",
                      "", " ".join(r["cameras"]), r["reason"])
    console.print(t)

"""`cabletrack aim`: the receiver's target pose on the focal line, and whether the sun is trackable."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from .common import console, fail, load_plant_or_exit, parsed, print_json
from .outputs import output_file
from .quantities import times_from_options


def aim_rows(plant, times) -> list[dict]:
    from cabletrack.optics import trajectory

    idx, a = trajectory(plant, times, trackable_only=False)
    return [{"time": t.isoformat(), "sun_vector": a.sun_vector[i].tolist(), "elevation_deg": float(np.degrees(a.elevation_rad[i])),
             "trackable": bool(a.trackable[i]), "reason": str(a.reason[i]),
             "receiver_center_m": a.center_m[i].tolist(), "receiver_axis": a.axis[i].tolist(),
             "curvature_center_m": a.curvature_center_m.tolist(), "useful_fraction": float(a.useful_fraction[i])}
            for i, t in enumerate(idx)]


def print_aim_table(rows: list[dict], timezone: str, title: str) -> None:
    t = Table(title=title, box=box.SIMPLE_HEAD)
    for col in ("time", "elev [deg]", "track", "centre E N up [m]", "axis E N up", "field", "reason"):
        t.add_column(escape(col), justify="right", no_wrap=col != "reason")
    for r in rows:
        local = pd.Timestamp(r["time"]).tz_convert(timezone).strftime("%H:%M")
        c, a = r["receiver_center_m"], r["receiver_axis"]
        t.add_row(local, f"{r['elevation_deg']:.1f}", "yes" if r["trackable"] else "no",
                  f"{c[0]:+6.2f} {c[1]:+6.2f} {c[2]:5.2f}", f"{a[0]:+.3f} {a[1]:+.3f} {a[2]:+.3f}",
                  f"{100 * r['useful_fraction']:.0f} %", r["reason"])
    console.print(t)


def aim(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    time: str | None = typer.Option(None, "--time", help="ISO-8601 time with offset, or now."),
    date: str | None = typer.Option(None, "--date", help="A local day YYYY-MM-DD at the site (with --step)."),
    step: str = typer.Option("10min", "--step", help="Step over the day, with its unit: 10min, 5s, 1h."),
    all_times: bool = typer.Option(False, "--all", help="With --date: also list the times that are not trackable."),
    plot: Path | None = typer.Option(None, "--plot", help="With --date: write a PNG of the sun path and the receiver's track."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output: a list of objects."),
) -> None:
    """The receiver's target pose for the sun: centre and axis on the focal line, trackable or why not."""
    if plot is not None and date is None:
        fail("--plot needs --date (a day's sun path)", key="--plot", value=plot, expected="--plot with --date")
    plot = output_file(plot, "--plot", suffixes=(".png",))
    p = load_plant_or_exit(plant)
    times = parsed(times_from_options, time, date, step, p.site.timezone)
    rows = aim_rows(p, times)
    if plot is not None:
        from cabletrack.optics import trajectory
        from cabletrack.report.sun_path import plot_sun_and_aim

        idx, result = trajectory(p, times, trackable_only=False)
        plot_sun_and_aim(idx, result, p, plot)
    if json:
        print_json(rows)
        return
    shown = rows if (all_times or time is not None) else [r for r in rows if r["trackable"]]
    print_aim_table(shown, p.site.timezone, f"{p.name}: receiver aim, local times ({p.site.timezone})")
    n_ok = sum(r["trackable"] for r in rows)
    console.print(f"{n_ok} of {len(rows)} times trackable")
    if plot is not None:
        console.print(f"plot: {plot}")


def register(app: typer.Typer) -> None:
    app.command("aim")(aim)

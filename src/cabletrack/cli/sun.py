"""`cabletrack sun`: apparent solar position and sun vectors through pvlib's SPA."""

from __future__ import annotations

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from .common import console, fail, load_plant_or_exit, parsed, print_json
from .quantities import parse_timezone
from .quantities import times_from_options


def sun_rows(times, where) -> list[dict]:
    from cabletrack.sun import solar_position, sun_vector_from_angles
    import numpy as np

    sp = solar_position(times, where)
    vec = sun_vector_from_angles(np.radians(sp["azimuth_deg"].to_numpy()), np.radians(sp["elevation_deg"].to_numpy()))
    return [{"time": t.isoformat(), "zenith_deg": float(r.zenith_deg), "azimuth_deg": float(r.azimuth_deg),
             "elevation_deg": float(r.elevation_deg), "sun_vector": v.tolist()}
            for t, r, v in zip(sp.index, sp.itertuples(), vec)]


def sun(
    plant: str | None = typer.Option(None, "--plant", help="Preset or TOML file: its site is used."),
    lat: float | None = typer.Option(None, "--lat", help="Latitude, north positive. [deg]"),
    lon: float | None = typer.Option(None, "--lon", help="Longitude, east positive. [deg]"),
    alt: float = typer.Option(0.0, "--alt", help="Altitude. [m]"),
    pressure: float = typer.Option(101325.0, "--pressure", help="Air pressure, for refraction. [Pa] (pascals, not hPa)"),
    temperature: float = typer.Option(12.0, "--temperature", help="Air temperature, for refraction. [degC]"),
    tz: str = typer.Option("UTC", "--tz", help="Time zone of --date's day with --lat/--lon (IANA name, e.g. Europe/Madrid)."),
    time: str | None = typer.Option(None, "--time", help="ISO-8601 time with offset, e.g. 2026-06-21T12:00:00+02:00, or now."),
    date: str | None = typer.Option(None, "--date", help="A local day YYYY-MM-DD (with --step) at the site."),
    step: str = typer.Option("10min", "--step", help="Step over the day, with its unit: 10min, 5s, 1h."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output: a list of objects."),
) -> None:
    """Apparent (refraction-corrected) zenith, azimuth east of north, elevation and the sun vector (x east,
    y north, z up). Pressure in pascals, temperature in degrees Celsius."""
    from cabletrack.sun import Location, location_from_site

    if plant is not None:
        if lat is not None or lon is not None:
            fail("give either --plant or --lat/--lon, not both")
        p = load_plant_or_exit(plant)
        where, timezone = location_from_site(p.site), p.site.timezone
    else:
        if lat is None or lon is None:
            fail("give --plant NAME|FILE, or both --lat and --lon")
        try:
            where = Location(lat, lon, alt, pressure, temperature)
        except ValueError as err:
            fail(str(err))
        timezone = parsed(parse_timezone, tz, "--tz")
    rows = sun_rows(parsed(times_from_options, time, date, step, timezone), where)
    if json:
        print_json(rows)
        return
    t = Table(title=f"apparent sun position (SPA), times in {timezone}", box=box.SIMPLE_HEAD)
    for col in ("time", "zenith [deg]", "azimuth [deg]", "elevation [deg]", "sun vector E N up"):
        t.add_column(escape(col), justify="right", no_wrap=True)
    import pandas as pd

    for r in rows:
        local = pd.Timestamp(r["time"]).tz_convert(timezone).strftime("%Y-%m-%d %H:%M:%S%z")
        v = r["sun_vector"]
        t.add_row(local, f"{r['zenith_deg']:.3f}", f"{r['azimuth_deg']:.3f}", f"{r['elevation_deg']:.3f}",
                  f"{v[0]:+.4f} {v[1]:+.4f} {v[2]:+.4f}")
    console.print(t)


def register(app: typer.Typer) -> None:
    app.command("sun")(sun)

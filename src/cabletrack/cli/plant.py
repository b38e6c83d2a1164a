"""`cabletrack plant show|validate|export`."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from cabletrack.exchange.atomic import write_text
from cabletrack.plant import PRESETS, preset_text

from .common import console, fail, load_plant_or_exit, print_json
from .outputs import output_file

app = typer.Typer(no_args_is_help=True, help=f"Plant descriptions: show, validate, export a preset ({', '.join(PRESETS)}).")


def _summary(p) -> dict:
    return {
        "name": p.name,
        "description": p.description,
        "site": p.site.model_dump(),
        "curvature_center_m": list(p.mirror.curvature_center_m),
        "zones": [z.model_dump() for z in p.mirror.zones],
        "towers": len(p.towers),
        "cables": len(p.cables),
        "receiver": {"length_m": p.receiver.length_m, "diameter_m": p.receiver.diameter_m,
                     "mass_kg": p.receiver.mass_kg, "leds": len(p.receiver.leds)},
        "cameras": [{"name": c.name, "model": c.model, "size_px": [c.image_width, c.image_height],
                     "focal_length_m": c.focal_length_m, "position_m": list(c.position_m)} for c in p.cameras],
        "reference_targets": len(p.reference_targets),
        "facts": p.facts,
        "assumptions": p.assumptions,
    }


@app.command()
def show(plant: str = typer.Argument(..., help="Preset name or TOML file."),
         json: bool = typer.Option(False, "--json", help="Machine-readable output.")) -> None:
    """Summarise a plant: site, mirror zones, robot, receiver, cameras, and which numbers are assumptions."""
    p = load_plant_or_exit(plant)
    s = _summary(p)
    if json:
        print_json(s)
        return
    site = p.site
    console.print(f"[bold]{p.name}[/]: {p.description}")
    console.print(f"site {site.latitude_deg:.3f} N, {site.longitude_deg:.3f} E, {site.altitude_m:.0f} m, "
                  f"{site.timezone}, {site.pressure_pa:.0f} Pa, {site.temperature_c:.0f} C, stow above "
                  f"{site.design_wind_m_s:g} m/s")
    t = Table(title="mirror zones (common centre of curvature "
                    f"{list(p.mirror.curvature_center_m)} m)")
    for col in ("zone", "inner r [m]", "outer r [m]", "sphere radius [m]", "modules"):
        t.add_column(escape(col))
    for z in p.mirror.zones:
        t.add_row(z.name, f"{z.inner_radius_m:g}", f"{z.outer_radius_m:g}", f"{z.sphere_radius_m:g}", str(z.modules))
    console.print(t)
    console.print(f"{len(p.towers)} towers, {len(p.cables)} cables; receiver {p.receiver.length_m:g} m x "
                  f"{p.receiver.diameter_m:g} m, {p.receiver.mass_kg:g} kg, {len(p.receiver.leds)} LEDs; "
                  f"{len(p.cameras)} cameras; {len(p.reference_targets)} reference targets")
    if p.cameras:  # the names that `render --camera` and `render accuracy --camera` ask for
        console.print("cameras: " + ", ".join(escape(c.name) for c in p.cameras), highlight=False)
    t = Table(title="assumptions (not public facts)")
    t.add_column("key")
    t.add_column("reason")
    for k, v in p.assumptions.items():
        t.add_row(k, escape(v))
    console.print(t)


@app.command()
def validate(file: Path = typer.Argument(..., help="Plant TOML file (or a preset name)."),
             json: bool = typer.Option(False, "--json", help="Machine-readable output.")) -> None:
    """Check a plant file against the schema; exit non-zero with each problem named."""
    from cabletrack.plant import PlantError, load_plant

    try:
        p = load_plant(str(file))
    except PlantError as err:
        if json:
            print_json({"valid": False, "errors": str(err).splitlines()[1:] or [str(err)],
                        "problems": [{**q, "value": str(q["value"]) if isinstance(q["value"], float) else q["value"]}
                                     for q in err.problems] or [{"key": None, "value": str(file), "expected": None,
                                                      "message": str(err)}]})
            raise typer.Exit(1)
        fail(str(err), code=1)
    if json:
        print_json({"valid": True, "name": p.name})
    else:
        console.print(f"{file}: valid plant {p.name!r}")


@app.command()
def export(name: str = typer.Argument(..., help=f"Preset: {', '.join(PRESETS)}."),
           output: Path | None = typer.Option(None, "-o", "--output", help="Write here instead of stdout."),
           force: bool = typer.Option(False, "--force", help="Overwrite an existing file.")) -> None:
    """Write a preset as TOML (with its comments): the starting point of your own plant."""
    from cabletrack.plant import PlantError

    try:
        text = preset_text(name)
    except PlantError as err:
        fail(str(err))
    if output is None:
        typer.echo(text, nl=False)
        return
    if output.exists() and not force:
        fail(f"{output} exists; pass --force to overwrite it", key="--output", value=output,
             expected="a new file, or --force")
    output = output_file(output, "--output", suffixes=(".toml",))
    write_text(output, text)
    console.print(f"wrote {output}")

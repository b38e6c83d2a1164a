"""`cabletrack demo`: the summer solstice on mosaic-30m, closed loop against open loop, into ./out/demo."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import console, fail, load_plant_or_exit, print_json

DEMO_PLANT = "mosaic-30m"
DEMO_DATE = "2026-06-21"


def demo(
    out: Path = typer.Option(Path("out/demo"), "--out", help="Output folder."),
    step: str = typer.Option("5s", "--step", help="Control period."),
    seed: int = typer.Option(0, "--seed", help="Seed of the twin."),
    json: bool = typer.Option(False, "--json", help="Machine-readable summary on stdout."),
) -> None:
    """Track the sun for a whole summer-solstice day on the mosaic-30m twin (closed and open loop on the
    same seed, 5 m/s wind with gusts) and write the report to ./out/demo/report.html."""
    from .simulate import parse_step, print_summary, run_simulation

    p = load_plant_or_exit(DEMO_PLANT)
    try:
        step_s = parse_step(step)
    except ValueError as err:
        fail(str(err))
    if not json:
        console.print(f"demo: {DEMO_PLANT} on {DEMO_DATE}, {step_s:.0f} s steps, closed and open loop -> {out}")
    summary = run_simulation(p, DEMO_DATE, step_s=step_s, mode="fast", seed=seed, open_loop=True, out=out,
                             show_progress=not json)
    if json:
        print_json({k: v for k, v in summary.items() if k not in ("events", "open_loop_events", "twin", "settings")})
        return
    print_summary(summary)
    console.print(f"[bold]open the report:[/] {Path(summary['report']).resolve()}")


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)

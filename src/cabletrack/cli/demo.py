"""`cabletrack demo`: the summer solstice on mosaic-30m, closed loop against open loop, into ./out/demo.

The twin's default cable model is the elastic catenary (cabletrack.cdpr), about 23 ms a step on the
2-core machine: the whole day at the controller's 5 s period, closed and open loop, takes about
6 to 8 min, so the demo runs the whole day at 15 s steps (2 min 25 s measured from a fresh clone,
2026-12-17) and says so; ``--step 5s`` gives the full-rate day (the figures of docs/simulation.md).
"""

from __future__ import annotations

from pathlib import Path

import typer

from .common import console, fail, load_plant_or_exit, parsed, print_json
from .outputs import output_folder
from .quantities import duration_seconds

DEMO_PLANT = "mosaic-30m"
DEMO_DATE = "2026-06-21"
DEMO_STEP = "15s"  # the whole day, closed and open loop, in about 2.5 min with the catenary


def demo(
    out: Path = typer.Option(Path("out/demo"), "--out", help="Output folder."),
    step: str = typer.Option(DEMO_STEP, "--step", help="Control period (15s keeps the whole day, closed and open loop, to about 2.5 min; 5s is the controller's period, about 6 to 8 min)."),
    kinematics: str = typer.Option("catenary", "--kinematics", help="catenary (default, with sag) or straight (no sag, faster)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the twin."),
    json: bool = typer.Option(False, "--json", help="Machine-readable summary on stdout."),
) -> None:
    """Track the sun for a whole summer-solstice day on the mosaic-30m twin (closed and open loop on the
    same seed, 5 m/s wind with gusts, catenary cables) and write the report to ./out/demo/report.html."""
    from .simulate import print_summary, run_simulation

    step_s = parsed(duration_seconds, step, "--step", maximum_s=600.0)
    if kinematics not in ("straight", "catenary"):
        fail(f"--kinematics must be straight or catenary, got {kinematics!r}", key="--kinematics", value=kinematics,
             expected="straight or catenary")
    out = output_folder(out, "--out")
    p = load_plant_or_exit(DEMO_PLANT)
    if not json:
        console.print(f"demo: {DEMO_PLANT} on {DEMO_DATE}, the whole day at {step_s:g} s steps "
                      f"({kinematics} cables), closed and open loop -> {out}")
        if step_s != p.controller.step_s:
            console.print(f"(the controller's own period is {p.controller.step_s:g} s; the demo steps at "
                          f"{step_s:g} s to keep the whole day to a few minutes; --step {p.controller.step_s:g}s "
                          "for the full-rate day)")
    summary = run_simulation(p, DEMO_DATE, step_s=step_s, mode="fast", seed=seed, open_loop=True, out=out,
                             show_progress=not json, kinematics=kinematics)
    if json:
        print_json({k: v for k, v in summary.items() if k not in ("events", "open_loop_events", "twin", "settings")})
        return
    print_summary(summary)
    console.print(f"[bold]open the report:[/] {Path(summary['report']).resolve()}")


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)

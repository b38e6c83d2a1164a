"""`cabletrack telemetry summary DB`: the figures of a run from its telemetry database;
`cabletrack telemetry export DB --format csv|parquet [-o DIR]`: its tables for other tools."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from cabletrack.runtime.summary import summarize
from cabletrack.runtime.telemetry import TelemetryError

from .common import console, fail, print_json

app = typer.Typer(no_args_is_help=True, help="Telemetry databases of `cabletrack run`: summary, export.")


def _fmt(v, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


@app.command()
def summary(db: Path = typer.Argument(..., help="The telemetry database (SQLite)."),
            json: bool = typer.Option(False, "--json", help="Machine-readable output.")) -> None:
    """Summarise a run: cycles and their rate, time in each state, transitions, measured deviation from
    the target, measurement uncertainty, latency per stage."""
    try:
        s = summarize(db)
    except TelemetryError as err:
        fail(str(err))
    if json:
        print_json(s)
        return
    if not s["cycles"]:
        console.print(f"{escape(str(db))}: no cycles recorded; events: {s['events'] or 'none'}")
        return
    console.print(f"[bold]{escape(str(db))}[/]: {s['cycles']} cycles from {s['start_utc']} to {s['end_utc']} "
                  f"({s['duration_s']:.1f} s), {_fmt(s['cycle_rate_hz'], 1, 3)} cycles per second")
    t = Table(title="states")
    for col in ("state", "time [s]", "fraction [%]"):
        t.add_column(escape(col))
    for k, v in s["state_seconds"].items():
        t.add_row(k, f"{v:.1f}", _fmt(s["state_fraction"][k], 100))
    console.print(t)
    t = Table(title="measurement (measured pose against the target)")
    t.add_column("figure")
    t.add_column("value")
    for name, key, scale, unit in (("valid measurements", "measurement_valid_fraction", 100, "%"),
                                   ("position deviation p50", "measured_position_deviation_p50_m", 1e3, "mm"),
                                   ("position deviation p95", "measured_position_deviation_p95_m", 1e3, "mm"),
                                   ("position deviation max", "measured_position_deviation_max_m", 1e3, "mm"),
                                   ("axis deviation p95", "measured_axis_deviation_p95_rad", 1e3, "mrad"),
                                   ("position sigma p95", "position_sigma_p95_m", 1e3, "mm")):
        t.add_row(escape(f"{name} [{unit}]"), _fmt(s[key], scale))
    console.print(t)
    if "true" in s:
        t = Table(title=f"against the twin's truth (simulate's figures, {s['true']['tracking_cycles']} tracking cycles)")
        t.add_column("figure")
        t.add_column("value")
        for name, key, unit in (("position error p50", "position_error_p50_m", "mm"),
                                ("position error p95", "position_error_p95_m", "mm"),
                                ("position error max", "position_error_max_m", "mm"),
                                ("axis error p95", "axis_error_p95_rad", "mrad"),
                                ("measurement error p50", "measurement_error_p50_m", "mm"),
                                ("measurement error p95", "measurement_error_p95_m", "mm")):
            t.add_row(escape(f"{name} [{unit}]"), _fmt(s["true"][key], 1e3))
        console.print(t)
    if s["latency_s"]:
        t = Table(title="latency per stage")
        for col in ("stage", "p50 [ms]", "p99 [ms]", "max [ms]"):
            t.add_column(escape(col))
        for stage, q in s["latency_s"].items():
            t.add_row(stage, _fmt(q["p50"], 1e3, 2), _fmt(q["p99"], 1e3, 2), _fmt(q["max"], 1e3, 2))
        console.print(t)
    tr = ", ".join(f"{k} x{n}" for k, n in s["transitions"].items()) or "none"
    console.print(f"events: {s['events'] or 'none'}; transitions: {escape(tr)}")


FORMATS = ("csv", "parquet")


@app.command()
def export(db: Path = typer.Argument(..., help="The telemetry database (SQLite)."),
           format: str = typer.Option("csv", "--format", help="csv | parquet."),
           out: Path = typer.Option(None, "-o", "--out", help="Output folder (default: the database's folder)."),
           json: bool = typer.Option(False, "--json", help="Machine-readable output (the files written).")) -> None:
    """Export the cycles, events and runs as flat tables, one file each (DB's name + .cycles.csv ...):
    per-cable arrays as one column per cable, the covariance as its 21 upper-triangle entries,
    latencies one column per stage, a twin's truth as true_* columns; the identified models taken
    (online identification) one row each, a column per parameter."""
    from cabletrack.exchange.atomic import atomic_path
    from cabletrack.runtime.telemetry import flat_tables

    from .outputs import output_folder

    if format not in FORMATS:
        fail(f"--format {format!r}: expected one of {', '.join(FORMATS)}", key="--format", value=format,
             expected=" | ".join(FORMATS))
    if format == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            fail("--format parquet needs pyarrow (pip install pyarrow); --format csv needs nothing")
    try:
        tables = flat_tables(db)
    except TelemetryError as err:
        fail(str(err))
    folder = output_folder(out if out is not None else db.resolve().parent, "--out")
    written = {}
    for name, df in tables.items():
        target = folder / f"{db.stem}.{name}.{format}"
        with atomic_path(target) as tmp:
            if format == "csv":
                d = df.copy()
                for c in d.columns:
                    if str(d[c].dtype).startswith("datetime64"):
                        d[c] = d[c].map(lambda t: t.isoformat(timespec="microseconds"))
                d.to_csv(tmp, index=False)
            else:
                df.to_parquet(tmp, index=False)
        written[name] = {"path": str(target), "rows": int(len(df)), "columns": int(df.shape[1])}
    if json:
        print_json(written)
        return
    for name, w in written.items():
        console.print(f"{name}: {w['rows']} rows, {w['columns']} columns -> {escape(w['path'])}")

"""cli.common: errors as text on stderr, or as the {"error": ...} object on stdout under --json; exit codes."""

from __future__ import annotations

import json

import typer
from typer.testing import CliRunner

from cabletrack.cli.common import BAD_INPUT, FAILED, fail, parsed, warn
from cabletrack.cli.quantities import parse_duration

app = typer.Typer()


@app.command()
def go(step: str = typer.Option("1h", "--step"), json: bool = typer.Option(False, "--json"),
       broken: bool = typer.Option(False, "--broken")) -> None:
    if broken:
        fail("no convergence [after 50 iterations]", FAILED)
    warn("a note [px]")
    parsed(parse_duration, step, "--step")
    typer.echo("ok")


def test_text_error_keeps_brackets_and_exit_code():
    r = CliRunner().invoke(app, ["--broken"])
    assert r.exit_code == FAILED == 1
    assert "error: no convergence [after 50 iterations]" in r.stderr and r.stdout == ""


def test_json_error_on_stdout():
    r = CliRunner().invoke(app, ["--step", "10", "--json"])
    assert r.exit_code == BAD_INPUT == 2
    err = json.loads(r.stdout)["error"]
    assert err["key"] == "--step" and err["value"] == "10" and "unit" in err["expected"]
    assert err["message"].startswith("--step '10': expected a duration")


def test_warning_on_stderr_and_success():
    r = CliRunner().invoke(app, ["--step", "5s"])
    assert r.exit_code == 0 and r.stdout == "ok\n" and "warning: a note [px]" in r.stderr

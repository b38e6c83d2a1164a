"""The app as a whole: every command's --help shows the units of its help strings, --version,
``python -m cabletrack``."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import typer
from typer.testing import CliRunner

import cabletrack
from cabletrack.cli.main import app

UNIT = re.compile(r"\[[^\]\[]+\]")


def _commands(cmd, path=()):
    """(path, command) of every command and group under ``cmd`` (a click command), depth first."""
    yield path, cmd
    for name, sub in sorted(getattr(cmd, "commands", {}).items()):
        yield from _commands(sub, path + (name,))


def test_every_help_shows_every_unit_of_its_help_strings():
    root = typer.main.get_command(app)
    checked = 0
    for path, cmd in _commands(root):
        texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
        units = {u for t in texts for u in UNIT.findall(t)}
        r = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "100"})
        assert r.exit_code == 0, (path, r.output)
        shown = " ".join(r.output.split())
        missing = [u for u in units if " ".join(u.split()) not in shown]
        assert not missing, f"cabletrack {' '.join(path)} --help drops {missing}"
        assert "\\[" not in r.output, f"cabletrack {' '.join(path)} --help shows a markup escape"
        checked += len(units)
    assert checked >= 15, "the walk found the commands' units"


def test_the_units_of_cdpr_ik_pose():
    r = CliRunner().invoke(app, ["cdpr", "ik", "--help"])
    assert "[m]" in r.output and "[deg]" in r.output and "[m/s]" in r.output and "--pose-deg" in r.output


def test_version():
    r = CliRunner().invoke(app, ["--version"])
    assert r.exit_code == 0 and r.output.strip() == f"cabletrack {cabletrack.__version__}"


def test_python_dash_m():
    src = str(Path(cabletrack.__file__).parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    r = subprocess.run([sys.executable, "-m", "cabletrack", "--version"], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"cabletrack {cabletrack.__version__}", r.stderr


def test_no_user_facing_text_cites_internal_documents():
    root = typer.main.get_command(app)
    for path, cmd in _commands(root):
        for t in [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]:
            assert "DESIGN.md" not in t and "the issue" not in t, (path, t)

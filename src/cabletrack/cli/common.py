"""Helpers shared by the CLI modules: loading a plant with a clean error, JSON output, exit codes."""

from __future__ import annotations

import json
import math
import shutil
import sys
from typing import Any, NoReturn

import numpy as np
import typer
from rich.console import Console

# Tables are wider than 80 columns; rich would squeeze them when stdout is not a terminal.
console = Console(width=max(shutil.get_terminal_size((120, 24)).columns, 110))
err_console = Console(stderr=True, width=max(shutil.get_terminal_size((120, 24)).columns, 110))


def fail(message: str, code: int = 2) -> NoReturn:
    """Print an error a user can act on (no traceback) and exit non-zero."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, markup=True)
    raise typer.Exit(code)


def load_plant_or_exit(name_or_path: str):
    from cabletrack.plant import PlantError, load_plant

    try:
        return load_plant(name_or_path)
    except PlantError as err:
        fail(str(err))


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if hasattr(x, "isoformat"):
        return x.isoformat()
    return x


def print_json(data: Any) -> None:
    """Machine-readable output on stdout: NaN and inf become null, numpy becomes lists."""
    sys.stdout.write(json.dumps(_jsonable(data), indent=2) + "\n")

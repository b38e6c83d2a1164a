"""Helpers shared by the CLI modules: loading a plant with a clean error, JSON output, exit codes.

Exit codes (docs/cli.md): 0 success; 2 bad input (a value, option or file that cannot be used);
1 a computation that failed on good input (no convergence, no trackable time, a run that stopped).
Under ``--json`` an error is ``{"error": {"key", "value", "expected", "message"}}`` on stdout.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from typing import Any, NoReturn

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape

# Tables are wider than 80 columns; rich would squeeze them when stdout is not a terminal.
console = Console(width=max(shutil.get_terminal_size((120, 24)).columns, 110))
# errors and warnings are not wrapped by rich: a path or value in them stays whole (the terminal wraps)
err_console = Console(stderr=True, soft_wrap=True)


BAD_INPUT, FAILED = 2, 1


def _json_requested() -> bool:
    """Whether the running command (or a parent group) was given --json."""
    try:  # typer >= 0.2x carries its own copy of click
        from typer._click.globals import get_current_context
    except ImportError:  # pragma: no cover - older typer on top of click
        from click import get_current_context

    ctx = get_current_context(silent=True)
    while ctx is not None:
        if ctx.params.get("json") or ctx.params.get("as_json"):
            return True
        ctx = ctx.parent
    return False


def fail(message: str, code: int = BAD_INPUT, *, key: str | None = None, value: Any = None,
         expected: str | None = None) -> NoReturn:
    """Print an error a user can act on (no traceback) and exit non-zero.

    key, value, expected: the option (or file) at fault, what was given and what was expected; under
    --json they make the ``{"error": ...}`` object on stdout, otherwise the message goes to stderr.
    """
    if _json_requested():
        print_json({"error": {"key": key, "value": None if value is None else str(value), "expected": expected,
                              "message": message}})
    else:
        err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, markup=True)
    raise typer.Exit(code)


def fail_bad(err) -> NoReturn:
    """fail() from a cli.quantities.BadValue (or cli.outputs.OutputError)."""
    fail(err.text, BAD_INPUT, key=err.key, value=err.value, expected=err.expected)


def parsed(parser, *args, **kw):
    """``parser(*args, **kw)`` (a cli.quantities parser, e.g. ``parsed(parse_duration, step, "--step")``),
    or a clean error exit naming the option."""
    from .quantities import BadValue

    try:
        return parser(*args, **kw)
    except BadValue as err:
        fail_bad(err)


def warn(message: str, warnings: list | None = None) -> None:
    """A warning on stderr; with a list, also kept there so that --json output can carry it."""
    if warnings is not None:
        warnings.append(message)
    err_console.print(f"[bold yellow]warning:[/] {escape(message)}", highlight=False, markup=True)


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

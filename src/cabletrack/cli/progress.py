"""Progress of the work of minutes, on stderr: a bar where the work counts its steps, a spinner with
the elapsed time where it cannot (a least-squares solve). Off under --json (stdout stays one JSON
document; stderr stays quiet for scripts) and when stderr is not a terminal unless asked."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, Iterator

from .common import err_console

__all__ = ["progress", "spinner"]


@contextmanager
def progress(label: str, *, enabled: bool = True, total: int | None = None) -> Iterator[Callable[[int, int | None], None]]:
    """A bar labelled ``label``; yields ``update(done, total)`` for the work to call."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=err_console, disable=not enabled,
                  transient=False) as bar:
        task = bar.add_task(label, total=total)

        def update(done: int, total: int | None = None) -> None:
            bar.update(task, completed=done, **({} if total is None else {"total": total}))

        yield update


@contextmanager
def spinner(label: str, *, enabled: bool = True) -> Iterator[None]:
    """A spinner with the elapsed time, for work that cannot count its steps."""
    if not enabled:
        yield
        return
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(), console=err_console,
                  transient=True) as sp:
        sp.add_task(label, total=None)
        yield

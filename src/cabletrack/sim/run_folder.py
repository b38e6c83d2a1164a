"""A ``simulate`` output folder, written and read in one place.

The folder holds ``summary.json`` (inputs, settings, the twin's drawn errors, the figures, events)
and one ``arrays_<loop>.npz`` per loop that ran (``closed``, and ``open`` when it ran alongside):
the arrays of ``sim.runner.ARRAYS`` and ``times_utc`` (ISO 8601 UTC strings). ``simulate`` writes
them; ``cdpr identify --simulation``, ``view`` and the bench read them back through ``read_run``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import atomic_path

SUMMARY = "summary.json"


class RunFolderError(ValueError):
    """A folder that is not a readable ``simulate`` output (the message says which file and why)."""


def arrays_file(folder: Path, loop: str) -> Path:
    """The arrays of one loop (``closed`` or ``open``) in a run folder."""
    return Path(folder) / f"arrays_{loop}.npz"


def save_arrays(path: Path, result) -> None:
    """A DayResult's arrays and its UTC times as a numpy .npz, written atomically."""
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, times_utc=result.times.strftime("%Y-%m-%dT%H:%M:%SZ").to_numpy(dtype=str),
                            **result.arrays)


def is_run_folder(folder: Path) -> bool:
    """The folder holds a summary and the closed loop's arrays (finished or not)."""
    folder = Path(folder)
    return (folder / SUMMARY).is_file() and arrays_file(folder, "closed").is_file()


@dataclass(frozen=True)
class RunFolder:
    """What ``simulate`` wrote: its summary and the closed (and, when it ran, open) loop's arrays."""

    path: Path
    summary: dict
    closed: dict
    open: dict | None

    @property
    def settings(self) -> dict:
        """The run's settings (plant, seed, twin errors' draw, models); RunFolderError when absent."""
        s = self.summary.get("settings")
        if not isinstance(s, dict):
            raise RunFolderError(f"{self.path}: {SUMMARY} has no 'settings' (a run stopped before its first step?)")
        return s


def read_run(folder) -> RunFolder:
    """Read a ``simulate`` output folder. Raises RunFolderError naming the file that is missing or bad."""
    folder = Path(folder)
    try:
        summary = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
        closed = dict(np.load(arrays_file(folder, "closed"), allow_pickle=False))
        opened = (dict(np.load(arrays_file(folder, "open"), allow_pickle=False))
                  if arrays_file(folder, "open").is_file() else None)
    except (OSError, ValueError) as err:
        raise RunFolderError(f"{folder}: not a simulate output folder ({SUMMARY} and arrays_closed.npz "
                             f"expected): {err}") from None
    if not isinstance(summary, dict):
        raise RunFolderError(f"{folder}: {SUMMARY} is not a JSON object")
    return RunFolder(folder, summary, closed, opened)

"""Provenance of a result file: what made it (STYLE.md, Outputs: files record their inputs, versions and settings).

One record, the same in every file cabletrack writes (camera and network YAML, JSON summaries)::

    created_utc : ISO-8601 time in UTC, to the second
    command     : the command line (``cabletrack calib intrinsic ...``), or what the caller names
    settings    : the options that shaped the result (JSON-able values)
    inputs      : [{path, sha256 (files only), bytes}] of the files and folders read
    versions    : python, cabletrack and its main dependencies

so that any figure in the file can be recomputed from the file alone.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import platform
import shlex
import sys
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = ["provenance", "versions", "sha256_file", "describe_inputs", "command_line"]

# cabletrack's main dependencies, by distribution name (the key is the name written in the file)
_DISTRIBUTIONS = {"cabletrack": "cabletrack", "numpy": "numpy", "scipy": "scipy", "opencv": "opencv-python",
                  "pandas": "pandas", "pvlib": "pvlib", "matplotlib": "matplotlib"}
_MODULES = {"cabletrack": "cabletrack", "numpy": "numpy", "scipy": "scipy", "opencv": "cv2", "pandas": "pandas",
            "pvlib": "pvlib", "matplotlib": "matplotlib"}


def _version_of(key: str) -> str:
    mod = sys.modules.get(_MODULES[key])  # what is running wins over what is installed
    v = getattr(mod, "__version__", None) if mod is not None else None
    if v:
        return str(v)
    for dist in (_DISTRIBUTIONS[key], "opencv-python-headless", "opencv-contrib-python") if key == "opencv" else (
            _DISTRIBUTIONS[key],):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return "not installed"


def versions() -> dict[str, str]:
    """Versions of python, cabletrack and its main dependencies (numpy, scipy, opencv, pandas, pvlib,
    matplotlib); 'not installed' for one that is absent."""
    out = {"python": platform.python_version()}
    out.update({k: _version_of(k) for k in _DISTRIBUTIONS})
    return out


def sha256_file(path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def describe_inputs(paths: Iterable) -> list[dict[str, Any]]:
    """One record per input: ``{path, sha256, bytes}`` for a file, ``{path, kind: 'folder'}`` for a
    folder, ``{path, kind: 'missing'}`` for a path that does not exist; other items (a preset's name,
    'self-calibrated') as ``{name}``. Paths are written as given (not resolved), so files stay portable."""
    out = []
    for p in paths:
        if p is None or p == "":
            continue
        if not isinstance(p, (str, os.PathLike)):
            out.append({"name": str(p)})
            continue
        q = Path(p)
        if q.is_file():
            out.append({"path": str(p), "sha256": sha256_file(q), "bytes": q.stat().st_size})
        elif q.is_dir():
            out.append({"path": str(p), "kind": "folder"})
        elif isinstance(p, str) and os.sep not in p and not q.suffix:
            out.append({"name": p})  # a name (a preset), not a path
        else:
            out.append({"path": str(p), "kind": "missing"})
    return out


def command_line(argv: list[str] | None = None) -> str:
    """The command line as a shell would take it back; ``argv`` defaults to ``sys.argv`` with the
    program written as ``cabletrack`` when run as the installed script or ``-m cabletrack.cli.main``."""
    argv = list(sys.argv if argv is None else argv)
    if argv and (Path(argv[0]).name in ("cabletrack", "main.py", "__main__.py") or argv[0] == "-m"):
        argv[0] = "cabletrack"
    return shlex.join(str(a) for a in argv)


def provenance(*, command: str | None = None, settings: Mapping[str, Any] | None = None,
               inputs: Iterable = (), created_utc: _dt.datetime | None = None) -> dict[str, Any]:
    """The provenance record of a result file (see the module docstring).

    command : the command line (default: this process's, see :func:`command_line`).
    settings : the options that made the result. inputs : files, folders or names read
    (:func:`describe_inputs`). created_utc : the time to record (default now).
    """
    t = created_utc or _dt.datetime.now(_dt.timezone.utc)
    return {"created_utc": t.astimezone(_dt.timezone.utc).isoformat(timespec="seconds"),
            "command": command_line() if command is None else command,
            "settings": dict(settings or {}),
            "inputs": describe_inputs(inputs),
            "versions": versions()}

"""One way to write a command's outputs: the folder checked (made, or refused) before any work, writes atomic.

Call :func:`output_file` (or :func:`output_folder`) on every output option at the top of a command, before
the work of minutes, so that a path under a regular file, in a folder that cannot be made or written, or
inside an input folder is refused at once with the option, the path and what was expected (a
:class:`OutputError`, shown by ``cli.common.fail_bad``). Then write through :mod:`cabletrack.exchange.atomic`
(:func:`write_image`, :func:`save_figure` here): a failed run never leaves half a file, nor clobbers the old one.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

from .quantities import BadValue

__all__ = ["OutputError", "output_file", "output_folder", "write_image", "save_figure", "check_output", "check_folder"]


class OutputError(BadValue):
    """An output path that cannot be used (key: the option, value: the path, expected: what would do)."""


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


def _make_folder(folder: Path, key: str, path: Path) -> None:
    """Make ``folder`` (and its parents) or raise OutputError saying why not."""
    base = _first_existing(folder)
    if base.exists() and not base.is_dir():
        raise OutputError(key, str(path), "a path whose folders are folders",
                          f"{key} {str(path)!r}: {str(base)!r} is a regular file, not a folder; "
                          "expected an output path in a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(key, str(path), "a writable folder",
                          f"{key} {str(path)!r}: the folder {str(base)!r} is not writable; expected a writable folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(key, str(path), "a folder that can be made",
                          f"{key} {str(path)!r}: cannot make the folder {str(folder)!r} ({err.strerror or err})") from None


def check_output(path, key: str = "--output", *, suffixes: Iterable[str] | None = None,
                 inputs: Iterable = (), into_inputs: bool = False) -> Path:
    """The checked output file ``path`` (its folder made), or OutputError.

    suffixes: accepted file extensions ('.png', ...), case-insensitive; inputs: the command's input files
    and folders: the output may not be one of them, nor (unless into_inputs) inside an input folder.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(key, str(path), "a file name", f"{key} {str(path)!r} is a folder; expected a file name")
    if suffixes is not None:
        suffixes = tuple(s.lower() for s in suffixes)
        if path.suffix.lower() not in suffixes:
            raise OutputError(key, str(path), f"a file name ending in {' or '.join(suffixes)}")
    for inp in inputs:
        if inp is None:
            continue
        inp = Path(inp)
        if inp.exists() and path.exists() and path.resolve() == inp.resolve():
            raise OutputError(key, str(path), "a file that is not one of the inputs",
                              f"{key} {str(path)!r} is also an input of this command; expected another file name")
        if inp.is_dir() and not into_inputs and _inside(path, inp):
            raise OutputError(key, str(path), "a path outside the input folders",
                              f"{key} {str(path)!r} is inside the input folder {str(inp)!r}; expected an output "
                              "outside it (outputs there would be read as inputs next time)")
    _make_folder(path.parent, key, path)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(key, str(path), "a writable file", f"{key} {str(path)!r} exists and is not writable")
    return path


def check_folder(path, key: str = "--out", *, inputs: Iterable = (), into_inputs: bool = False) -> Path:
    """The checked output folder ``path`` (made), or OutputError (a file there, not writable, an input folder)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(key, str(path), "a folder", f"{key} {str(path)!r} is a regular file; expected a folder")
    for inp in inputs:
        if inp is not None and Path(inp).is_dir() and not into_inputs and _inside(path, Path(inp)):
            raise OutputError(key, str(path), "a folder outside the input folders",
                              f"{key} {str(path)!r} is inside the input folder {str(inp)!r}; expected a folder outside it")
    _make_folder(path, key, path)
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(key, str(path), "a writable folder", f"{key} {str(path)!r} is not writable")
    return path


def output_file(path, key: str = "--output", **kw) -> Path | None:
    """check_output for a CLI command: None passes through; a bad path exits with the CLI's error."""
    from .common import fail_bad

    if path is None:
        return None
    try:
        return check_output(path, key, **kw)
    except OutputError as err:
        fail_bad(err)


def output_folder(path, key: str = "--out", **kw) -> Path | None:
    """check_folder for a CLI command: None passes through; a bad path exits with the CLI's error."""
    from .common import fail_bad

    if path is None:
        return None
    try:
        return check_folder(path, key, **kw)
    except OutputError as err:
        fail_bad(err)


def write_image(path, img, params=()) -> Path:
    """Write an image with OpenCV through a temporary file; ValueError if OpenCV cannot (the extension)."""
    import cv2

    from cabletrack.exchange.atomic import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        try:
            ok = cv2.imwrite(str(tmp), img, list(params))  # the temporary keeps the suffix OpenCV goes by
        except cv2.error:
            ok = False
        if not ok:
            raise ValueError(f"cannot write {path} (unsupported extension? use .png)")
    return path


def save_figure(fig, path, dpi: int = 110) -> Path:
    """Write a matplotlib figure (PNG) through a temporary file: a failure never clobbers the old one."""
    from cabletrack.exchange.atomic import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".").lower() or "png")
    return path

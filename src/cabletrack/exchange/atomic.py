"""Atomic writes: every result file is written to a temporary file next to it, then renamed over it.

A reader never sees a half-written file, and a writer that fails (an exception, a full disk, a
``cv2.imwrite`` that returns False and the caller raises) leaves the old file byte for byte as it was
and no temporary behind. The rename is ``os.replace``: atomic on POSIX and on Windows when both names
are on one file system, which the temporary's place (the target's own directory) guarantees.

``atomic_path`` is for writers that take a path (``cv2.FileStorage``, ``Figure.savefig``,
``cv2.imwrite``, ``np.savez``): the temporary keeps the target's suffix, so the writer picks the
same format as it would for the target.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
from pathlib import Path
from typing import Any, Callable, Iterator

__all__ = ["atomic_path", "write_bytes", "write_text", "write_json", "temporary_name"]


def temporary_name(path) -> Path:
    """A fresh hidden name next to ``path`` that ends in ``path``'s suffix (``.x.3f9a1c2b.tmp.png``)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{secrets.token_hex(4)}.tmp{path.suffix}")


def _fsync_file(p: Path) -> None:
    fd = os.open(p, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(d: Path) -> None:
    # the rename itself is durable only once the directory is synced (POSIX; Windows cannot open a directory)
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """A temporary path to write to; on a clean exit it is synced and renamed to ``path``.

    Usage: ``with atomic_path(out) as tmp: fig.savefig(tmp)``. On an exception inside the block the
    temporary is removed and ``path`` is left untouched; a block that writes nothing raises
    FileNotFoundError. The parent directory must exist. Returns (yields) the temporary [Path].
    """
    path = Path(path)
    tmp = temporary_name(path)
    try:
        yield tmp
        if not tmp.is_file():
            raise FileNotFoundError(f"nothing was written to {str(tmp)!r} for {str(path)!r}")
        _fsync_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically. Returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "xb") as f:
            f.write(data)
    return path


def write_text(path, text: str, *, encoding: str = "utf-8", newline: str | None = None) -> Path:
    """Write ``text`` to ``path`` atomically (``newline`` as for ``open``). Returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "x", encoding=encoding, newline=newline) as f:
            f.write(text)
    return path


def write_json(path, obj: Any, *, indent: int | None = 2, default: Callable[[Any], Any] | None = None,
               final_newline: bool = True) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (``json.dumps(obj, indent=indent, default=default)``).

    The text is made before the file is touched, so an object that cannot be serialised leaves the
    old file as it was. Returns the path.
    """
    text = json.dumps(obj, indent=indent, default=default)
    return write_text(path, text + ("\n" if final_newline else ""))

"""Target layout CSV: the receiver's LEDs (in R) or surveyed reference targets (in W).

Format (DESIGN.md, "Files that users exchange")::

    id,x_m,y_m,z_m[,sigma_m]
    T01,1.250000,-0.400000,2.000000,0.0002
    7,0.100000,0.000000,0.500000

- ``id``: the target's name, a string (``T01``, ``led7``). Ids are unique in a file.
- ``x_m, y_m, z_m``: position [m], finite.
- ``sigma_m`` (optional column): survey standard deviation per axis [m], positive; an empty cell
  means "not given" (NaN in :class:`Targets`, the caller's default applies).
- Other columns are ignored; blank lines are skipped; a UTF-8 byte-order mark is accepted.

Ids (:func:`target_id`, used by every reader of ids): text is stripped of surrounding spaces, and
a decimal integer reads as its decimal string, without leading zeros or a plus sign (``7``, ``007``
and ``+7`` all read ``"7"``), so that files written with integer ids read
as before and the same LED matches across a layout CSV and an observations file (whose JSON may
carry ``7`` or ``"7"``). Any other text is kept as is: ``T01`` and ``T1`` are different targets.
"""

from __future__ import annotations

import csv
import math
import numbers
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import atomic_path

__all__ = ["Targets", "target_id", "id_key", "read_targets", "write_targets", "HEADER"]

HEADER = ("id", "x_m", "y_m", "z_m")
_INTEGER = re.compile(r"[+-]?[0-9]+")


def target_id(value, where: str = "id") -> str:
    """The canonical string of a target or LED id: an integer (or its decimal text) as its decimal
    string, any other non-empty text stripped. Raises ``ValueError`` naming ``where`` and the value."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{where}: an id must be a string or an integer, got {value!r}")
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        if math.isfinite(v) and v == int(v):  # 7.0 from a writer that had only floats
            return str(int(v))
        raise ValueError(f"{where}: an id must be a string or an integer, got {value!r}")
    if isinstance(value, str):
        s = value.strip()
        if not s:
            raise ValueError(f"{where}: the id is empty")
        return str(int(s)) if _INTEGER.fullmatch(s) else s
    raise ValueError(f"{where}: an id must be a string or an integer, got {value!r}")


def id_key(i: str) -> tuple:
    """Sort key of canonical ids: the empty id (unknown) first, then integer ids by value, then
    the other names as text (``sorted(ids, key=id_key)``: integer ids keep their numeric order)."""
    if i == "":
        return (0, 0, "")
    return (1, int(i), "") if _INTEGER.fullmatch(i) else (2, 0, i)


@dataclass(frozen=True)
class Targets:
    """Named points: ids (m,) str, positions_m (m, 3) [m], sigma_m (m,) [m] (NaN where not given)."""

    ids: np.ndarray
    positions_m: np.ndarray
    sigma_m: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def index(self) -> dict[str, int]:
        """id -> row."""
        return {str(i): k for k, i in enumerate(self.ids)}

    def by_id(self, default_sigma_m: float = 0.001) -> dict[str, tuple[np.ndarray, float]]:
        """id -> (position (3,) [m], sigma [m]), ``default_sigma_m`` where the file gives none (the
        form of ``calibration.network.calibrate_network``'s ``reference``)."""
        sig = np.where(np.isfinite(self.sigma_m), self.sigma_m, default_sigma_m)
        return {str(i): (self.positions_m[k].copy(), float(sig[k])) for k, i in enumerate(self.ids)}


def _number(text, name: str, where: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{where}: {name} must be finite, got {text!r}")
    return v


def read_targets(path) -> Targets:
    """Read a target layout CSV (module docstring). Raises ``ValueError`` naming the file, the line,
    the value and what was expected."""
    path = Path(path)
    ids: list[str] = []
    pos: list[list[float]] = []
    sig: list[float] = []
    first: dict[str, int] = {}
    with path.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        heads = [h.strip() for h in header] if header is not None else []
        if tuple(heads[:4]) != HEADER:
            raise ValueError(f"{path}, line 1: the header must start 'id,x_m,y_m,z_m' (optionally ',sigma_m'), "
                             f"got {','.join(heads) if header is not None else 'an empty file'!r}")
        col_sigma = heads.index("sigma_m") if "sigma_m" in heads else None
        for row in reader:
            k = reader.line_num
            if not any(c.strip() for c in row):
                continue
            where = f"{path}, line {k}"
            if len(row) < len(heads):
                raise ValueError(f"{where}: expected {len(heads)} values ({','.join(heads)}), got {len(row)}: "
                                 f"{','.join(row)!r}")
            i = target_id(row[0], f"{where}: id")
            if i in first:
                raise ValueError(f"{where}: duplicate id {i!r} (first on line {first[i]})")
            first[i] = k
            xyz = [_number(row[c], n, where) for c, n in ((1, "x_m"), (2, "y_m"), (3, "z_m"))]
            s = math.nan
            if col_sigma is not None and row[col_sigma].strip():
                s = _number(row[col_sigma], "sigma_m", where)
                if s <= 0:
                    raise ValueError(f"{where}: sigma_m must be positive, got {row[col_sigma]!r}")
            ids.append(i)
            pos.append(xyz)
            sig.append(s)
    return Targets(np.array(ids, dtype=str), np.array(pos, float).reshape(-1, 3), np.array(sig, float))


def write_targets(path, ids, positions_m, sigma_m=None) -> None:
    """Write a target layout CSV: positions to the micrometre, ``sigma_m`` (m,) [m] as a column when
    given (NaN entries left empty). Ids are written as :func:`target_id` reads them."""
    P = np.asarray(positions_m, float).reshape(-1, 3)
    names = [target_id(i, "write_targets") for i in np.asarray(ids, dtype=object).reshape(-1)]
    if len(names) != len(P):
        raise ValueError(f"write_targets: {len(names)} ids for {len(P)} positions")
    if len(set(names)) != len(names):
        raise ValueError(f"write_targets: ids must be unique, got {names}")
    if not np.all(np.isfinite(P)):
        raise ValueError("write_targets: positions must be finite")
    S = None if sigma_m is None else np.broadcast_to(np.asarray(sigma_m, float), (len(P),))
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow([*HEADER, "sigma_m"] if S is not None else HEADER)
        for k, (i, p) in enumerate(zip(names, P)):
            row = [i, *(f"{v:.6f}" for v in p)]
            if S is not None:
                row.append(f"{S[k]:.6g}" if math.isfinite(S[k]) else "")
            w.writerow(row)

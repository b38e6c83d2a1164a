"""Observations JSON / JSON Lines: the blobs that cameras see, frame by frame, and the frame class.

Format (DESIGN.md, "Files that users exchange"): one frame is a JSON object ::

    {"time": "2026-06-21T10:00:00+00:00" or null,
     "cameras": {"<camera name>": [[x, y], [x, y, sigma_px], [x, y, sigma_px, id], ...]}}

with pixel coordinates as docs/conventions.md defines them (origin at the centre of the top-left
pixel). Per blob: ``x, y`` [px] (null reads as NaN: a blob that the detector lost), optionally
``sigma_px`` (per-axis standard deviation [px], positive, or null when unknown), optionally an id
(a string, or an integer read as its decimal string: :func:`cabletrack.exchange.targets.target_id`;
null when unknown). A sequence of frames is JSON Lines, one such object per line; a file that is one
JSON object (on one line or pretty-printed) is one frame.

:class:`Observations` is the frame in memory, the one class that pose estimation, the simulators
and the calibration's readers exchange.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import write_text
from cabletrack.exchange.targets import target_id

__all__ = ["Observations", "observations_from_json", "observations_to_json", "read_observations",
           "write_observations", "NO_ID"]

NO_ID = ""  # the id of a blob whose identity is unknown


@dataclass
class Observations:
    """The blobs of one frame, per camera name.

    uv: name -> (k, 2) blob centres [px]; sigma_px: name -> (k,) per-axis sigma [px] (NaN: unknown);
    ids: name -> (k,) str target or LED ids (``NO_ID``, the empty string, where unknown), only for
    the cameras whose blobs carry identities; time: ISO-8601 or None; truth_led: name -> (k,) the
    true LED row of simulated blobs in their layout (-1 spurious), kept by the simulators for
    studies: never read by an estimator nor written to files.
    """

    uv: dict[str, np.ndarray]
    sigma_px: dict[str, np.ndarray] = field(default_factory=dict)
    ids: dict[str, np.ndarray] = field(default_factory=dict)
    time: str | None = None
    truth_led: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_blobs(self) -> int:
        return int(sum(len(v) for v in self.uv.values()))


def _coordinate(v, what: str, where: str) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: {what} must be a number or null, got {v!r}")
    return float(v)


def observations_from_json(doc, *, where: str = "observations") -> Observations:
    """An :class:`Observations` from the parsed JSON object of one frame.

    Raises ``ValueError`` naming ``where``, the camera, the blob and what was expected.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("cameras"), dict):
        raise ValueError(f"{where}: expected an object with a 'cameras' map of camera name -> [[x, y], ...], "
                         f"got {str(doc)[:80]!r}")
    time = doc.get("time")
    if time is not None and not isinstance(time, str):
        raise ValueError(f"{where}: 'time' must be an ISO-8601 string or null, got {time!r}")
    obs = Observations(uv={}, sigma_px={}, ids={}, time=time)
    for name, blobs in doc["cameras"].items():
        if not isinstance(blobs, list):
            raise ValueError(f"{where}: camera {name!r}: expected a list of blobs [x, y(, sigma_px(, id))], "
                             f"got {blobs!r}")
        n = len(blobs)
        uv = np.empty((n, 2))
        sig = np.full(n, np.nan)
        ids = [NO_ID] * n
        for j, b in enumerate(blobs):
            at = f"{where}: camera {name!r}, blob {j}"
            if not isinstance(b, list) or not 2 <= len(b) <= 4:
                raise ValueError(f"{at}: expected [x, y], [x, y, sigma_px] or [x, y, sigma_px, id], got {b!r}")
            uv[j] = _coordinate(b[0], "x", at), _coordinate(b[1], "y", at)
            if len(b) >= 3 and b[2] is not None:
                s = _coordinate(b[2], "sigma_px", at)
                if not (math.isfinite(s) and s > 0):
                    raise ValueError(f"{at}: sigma_px must be positive or null, got {b[2]!r}")
                sig[j] = s
            if len(b) == 4 and b[3] is not None:
                ids[j] = target_id(b[3], f"{at}: id")
        obs.uv[name] = uv
        obs.sigma_px[name] = sig
        if any(i != NO_ID for i in ids):
            obs.ids[name] = np.array(ids, dtype=object).astype(str)
    return obs


def _number_out(v: float, decimals: int | None):
    if not math.isfinite(v):
        return None
    return round(v, decimals) if decimals is not None else v


def observations_to_json(obs: Observations, *, decimals: int | None = None) -> dict:
    """The JSON object of one frame: blobs ``[x, y, sigma_px]`` (sigma null where unknown), plus the
    id (null where unknown) for the cameras whose blobs carry ids. ``decimals`` rounds the numbers
    (None: exact, the shortest text that reads back to the same float)."""
    cams = {}
    for name, uv in obs.uv.items():
        uv = np.asarray(uv, float).reshape(-1, 2)
        sig = np.asarray(obs.sigma_px.get(name, np.full(len(uv), np.nan)), float).reshape(-1)
        ids = obs.ids.get(name)
        if len(sig) != len(uv) or (ids is not None and len(ids) != len(uv)):
            raise ValueError(f"camera {name!r}: sigma_px and ids must have one entry per blob ({len(uv)})")
        rows = []
        for j in range(len(uv)):
            row = [_number_out(float(uv[j, 0]), decimals), _number_out(float(uv[j, 1]), decimals),
                   _number_out(float(sig[j]), decimals)]
            if ids is not None:
                row.append(None if str(ids[j]) == NO_ID else target_id(ids[j], f"camera {name!r}, blob {j}: id"))
            rows.append(row)
        cams[name] = rows
    return {"time": obs.time, "cameras": cams}


def read_observations(path) -> list[Observations]:
    """Frames from a JSON file (one frame) or a JSON Lines file (one frame per line, blank lines
    skipped). Raises ``ValueError`` naming the file, the line and the problem."""
    path = Path(path)
    text = path.read_text(encoding="utf-8-sig")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        pass
    else:
        return [observations_from_json(doc, where=str(path))]
    frames = []
    for k, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}, line {k}: not JSON ({err.msg} at column {err.colno})") from None
        frames.append(observations_from_json(doc, where=f"{path}, line {k}"))
    return frames


def write_observations(path, frames, *, decimals: int | None = None) -> None:
    """Write frames: one frame as a JSON object unless the suffix is ``.jsonl``, else JSON Lines.
    ``decimals`` as :func:`observations_to_json`. (Written in place, not atomically.)"""
    frames = list(frames)
    path = Path(path)
    if len(frames) == 1 and path.suffix != ".jsonl":
        text = json.dumps(observations_to_json(frames[0], decimals=decimals))
    else:
        text = "\n".join(json.dumps(observations_to_json(f, decimals=decimals)) for f in frames)
    write_text(path, text + "\n")

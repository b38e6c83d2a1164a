"""Multi-camera point observations for the network's self-calibration, and their file formats.

An :class:`Observations` holds every 2-D detection as one row of flat arrays (camera index,
point index, pixel coordinates, sigma): the form a bundle adjustment works on. A *point* is one
physical 3-D point: one LED in one frame (a moving LED or the receiver's LEDs, identified by
``(frame, id)``), or one fixed target seen in every frame (identified by ``id`` alone, a
*static* id: reference targets).

Formats read and written:

- JSON Lines (DESIGN.md): one frame per line, ``{"time": ISO-8601 or null, "cameras":
  {"<name>": [[x, y], [x, y, sigma_px], [x, y, sigma_px or null, id], ...]}}``. Blobs without an
  id are usable only when each camera sees at most one blob in that frame (a single LED wand);
  other id-less blobs cannot be matched across cameras and are counted as skipped.
- MultiCamSelfCal (Svoboda, Martinec, Pajdla, "A convenient multi-camera self-calibration for
  virtual environments", PRESENCE 14(4), 2005): a folder with ``points.dat`` (3 rows per camera:
  x, y, 1; one column per frame; NaN where unseen), ``IdMat.dat`` (1 = seen), ``Res.dat`` (width,
  height per camera), ``camera_order.txt`` (names) and ``multicamselfcal.cfg``; where present,
  one ``.rad`` file per camera named ``<Basename><1-based index>.rad`` holding ``K11 .. K33`` and
  ``kc1 .. kc4`` (the Caltech camera calibration toolbox's convention: kc1, kc2 radial, kc3, kc4
  tangential, the same order and meaning as OpenCV's k1, k2, p1, p2).

Pixel coordinates follow docs/conventions.md (origin at the centre of the top-left pixel).
"""

from __future__ import annotations

import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import atomic_path

log = logging.getLogger(__name__)

__all__ = ["Observations", "Intrinsics", "read_jsonl", "write_jsonl", "read_mcsc", "read_observations"]


@dataclass
class Intrinsics:
    """Known intrinsics of one camera: pinhole ``K`` (3, 3) [px] and OpenCV distortion (k1 k2 p1 p2 [k3])."""

    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    width: int | None = None
    height: int | None = None


@dataclass
class Observations:
    """Flat table of 2-D observations of 3-D points by named cameras.

    Attributes
    ----------
    camera_names : list[str], length n_cam
    image_size : (n_cam, 2) int [px], width and height; 0 where unknown.
    cam : (n_obs,) int, camera index of each observation.
    point : (n_obs,) int, point index of each observation (0 .. n_points - 1).
    uv : (n_obs, 2) float [px], observed pixel coordinates.
    sigma_px : (n_obs,) float [px], standard deviation per axis (1 where not given).
    point_frame : (n_points,) int, frame index of each point (-1 for a static target).
    point_id : (n_points,) int, LED or target id of each point (-1 when the blob had no id).
    times : list of str or None, one per frame.
    intrinsics : dict name -> Intrinsics, where known (from the input; may be empty).
    source : dict, where the observations came from (recorded in outputs).
    """

    camera_names: list[str]
    image_size: np.ndarray
    cam: np.ndarray
    point: np.ndarray
    uv: np.ndarray
    sigma_px: np.ndarray
    point_frame: np.ndarray
    point_id: np.ndarray
    times: list = field(default_factory=list)
    intrinsics: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.cam = np.asarray(self.cam, dtype=int)
        self.point = np.asarray(self.point, dtype=int)
        self.uv = np.asarray(self.uv, dtype=float).reshape(-1, 2)
        self.sigma_px = np.asarray(self.sigma_px, dtype=float)
        self.point_frame = np.asarray(self.point_frame, dtype=int)
        self.point_id = np.asarray(self.point_id, dtype=int)
        self.image_size = np.asarray(self.image_size, dtype=int).reshape(-1, 2)
        n = len(self.cam)
        for name in ("point", "uv", "sigma_px"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"Observations.{name} has {len(getattr(self, name))} rows, expected {n} (one per observation)")
        if len(self.image_size) != len(self.camera_names):
            raise ValueError(f"image_size has {len(self.image_size)} rows, expected {len(self.camera_names)} (one per camera)")
        if n and (self.cam.min() < 0 or self.cam.max() >= len(self.camera_names)):
            raise ValueError(f"camera index out of range 0..{len(self.camera_names) - 1}")
        if n and (self.point.min() < 0 or self.point.max() >= len(self.point_frame)):
            raise ValueError(f"point index out of range 0..{len(self.point_frame) - 1}")

    @property
    def n_cameras(self) -> int:
        return len(self.camera_names)

    @property
    def n_points(self) -> int:
        return len(self.point_frame)

    @property
    def n_obs(self) -> int:
        return len(self.cam)

    def subset(self, keep: np.ndarray) -> "Observations":
        """Observations with only the rows where ``keep`` (n_obs,) bool is true; points renumbered."""
        keep = np.asarray(keep, dtype=bool)
        used, new_point = np.unique(self.point[keep], return_inverse=True)
        return Observations(list(self.camera_names), self.image_size.copy(), self.cam[keep], new_point,
                            self.uv[keep], self.sigma_px[keep], self.point_frame[used], self.point_id[used],
                            list(self.times), dict(self.intrinsics), dict(self.source))

    def every_nth_frame(self, n: int) -> "Observations":
        """Keep the points of every n-th frame (and every static target)."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        pf = self.point_frame[self.point]
        return self.subset((pf < 0) | (pf % n == 0))

    def merge_repeated(self, *, reject_px: float = 2.0) -> "Observations":
        """One observation per (point, camera): repeated sightings (a static target seen in every
        frame) become their mean, with sigma / sqrt(n), after dropping those further than
        ``reject_px`` from the group's median. Equivalent, to first order, to keeping them all,
        at a fraction of the cost. ``source['merged_from']`` counts the rows merged."""
        key = self.point * self.n_cameras + self.cam
        uk, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        if len(uk) == len(key):
            return self
        order = np.argsort(inv, kind="stable")
        starts = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        uv = np.zeros((len(uk), 2))
        sig = np.zeros(len(uk))
        single = cnt == 1
        first = order[starts]
        uv[single] = self.uv[first[single]]
        sig[single] = self.sigma_px[first[single]]
        for g in np.flatnonzero(~single):
            rows = order[starts[g]:starts[g] + cnt[g]]
            x = self.uv[rows]
            med = np.median(x, axis=0)
            ok = np.linalg.norm(x - med, axis=1) <= reject_px
            if not ok.any():
                ok[:] = True
            w = 1.0 / self.sigma_px[rows[ok]] ** 2
            uv[g] = np.sum(x[ok] * w[:, None], axis=0) / w.sum()
            sig[g] = 1.0 / np.sqrt(w.sum())
        src = dict(self.source)
        src["merged_from"] = int(len(key))
        return Observations(list(self.camera_names), self.image_size.copy(), uk % self.n_cameras, uk // self.n_cameras,
                            uv, sig, self.point_frame.copy(), self.point_id.copy(), list(self.times),
                            dict(self.intrinsics), src)

    def static_point(self, target_id: int) -> int:
        """Index of the static point (fixed target) with that id, or -1."""
        hit = np.flatnonzero((self.point_frame < 0) & (self.point_id == target_id))
        return int(hit[0]) if len(hit) else -1

    def views_per_point(self) -> np.ndarray:
        """(n_points,) number of distinct cameras that see each point."""
        pairs = np.unique(np.stack([self.point, self.cam], axis=1), axis=0)
        return np.bincount(pairs[:, 0], minlength=self.n_points)

    def covisibility(self) -> np.ndarray:
        """(n_cam, n_cam) number of points seen by both cameras (diagonal: points seen by that camera)."""
        A = np.zeros((self.n_points, self.n_cameras), dtype=bool)
        A[self.point, self.cam] = True
        Ai = A.astype(np.int64)
        return Ai.T @ Ai


def _from_records(names, sizes, rows, times, static_ids, source, intrinsics=None) -> Observations:
    """Build from rows (frame, cam, id, x, y, sigma)."""
    rows = np.asarray(rows, dtype=float).reshape(-1, 6)
    frame = rows[:, 0].astype(int)
    ids = rows[:, 2].astype(int)
    static = np.isin(ids, np.asarray(sorted(static_ids), dtype=int)) & (ids >= 0) if static_ids else np.zeros(len(rows), bool)
    key_frame = np.where(static, -1, frame)
    keys = np.stack([key_frame, ids], axis=1)
    uniq, point = np.unique(keys, axis=0, return_inverse=True)
    sigma = rows[:, 5]
    sigma = np.where(np.isfinite(sigma) & (sigma > 0), sigma, 1.0)
    return Observations(list(names), np.asarray(sizes, dtype=int).reshape(-1, 2), rows[:, 1].astype(int),
                        point.ravel(), rows[:, 3:5], sigma, uniq[:, 0], uniq[:, 1], list(times),
                        dict(intrinsics or {}), dict(source))


def read_jsonl(path, *, static_ids=(), camera_names=None, image_size=None) -> Observations:
    """Read JSON Lines observations (DESIGN.md), one frame per line.

    Parameters
    ----------
    path : file of JSON Lines.
    static_ids : ids of fixed targets: all their observations, in every frame, are one point.
    camera_names : optional order of the cameras (default: order of first appearance).
    image_size : optional dict name -> (width, height) [px].
    """
    path = Path(path)
    names: list[str] = list(camera_names or [])
    index = {n: i for i, n in enumerate(names)}
    rows, times, skipped = [], [], 0
    with path.open() as fh:
        for lineno, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as err:
                raise ValueError(f"{path}:{lineno}: not valid JSON ({err.msg})") from None
            if not isinstance(rec, dict) or not isinstance(rec.get("cameras"), dict):
                raise ValueError(f"{path}:{lineno}: expected an object with a 'cameras' mapping, got {line[:80]!r}")
            f = len(times)
            times.append(rec.get("time"))
            for name, blobs in rec["cameras"].items():
                if name not in index:
                    if camera_names is not None:
                        raise ValueError(f"{path}:{lineno}: unknown camera {name!r}; expected one of {names}")
                    index[name] = len(names)
                    names.append(name)
                c = index[name]
                no_id = [b for b in blobs if len(b) < 4 or b[3] is None]
                for b in blobs:
                    if not isinstance(b, (list, tuple)) or not 2 <= len(b) <= 4:
                        raise ValueError(f"{path}:{lineno}: camera {name!r}: a blob must be [x, y], [x, y, sigma] "
                                         f"or [x, y, sigma, id], got {b!r}")
                    has_id = len(b) == 4 and b[3] is not None
                    if not has_id and len(no_id) > 1:
                        skipped += 1
                        continue
                    sigma = b[2] if len(b) >= 3 and b[2] is not None else math.nan
                    rows.append((f, c, int(b[3]) if has_id else -1, float(b[0]), float(b[1]), float(sigma)))
    if skipped:
        log.warning("%s: %d blobs without identities in frames with several blobs were skipped", path, skipped)
    sizes = np.zeros((len(names), 2), dtype=int)
    for n, wh in (image_size or {}).items():
        if n in index:
            sizes[index[n]] = wh
    return _from_records(names, sizes, rows, times, set(static_ids),
                         {"format": "jsonl", "path": str(path), "skipped_blobs": skipped})


def write_jsonl(path, obs: Observations) -> None:
    """Write observations as JSON Lines (one object per frame; static targets go to frame 0)."""
    n_frames = max(len(obs.times), int(obs.point_frame.max(initial=-1)) + 1, 1)
    frames: list[dict] = [dict() for _ in range(n_frames)]
    pf = obs.point_frame[obs.point]
    pid = obs.point_id[obs.point]
    for k in range(obs.n_obs):
        f = max(int(pf[k]), 0)
        blob = [float(obs.uv[k, 0]), float(obs.uv[k, 1]), float(obs.sigma_px[k])]
        if pid[k] >= 0:
            blob.append(int(pid[k]))
        frames[f].setdefault(obs.camera_names[obs.cam[k]], []).append(blob)
    with atomic_path(path) as tmp, tmp.open("w") as fh:
        for f, cams in enumerate(frames):
            t = obs.times[f] if f < len(obs.times) else None
            fh.write(json.dumps({"time": t, "cameras": cams}) + "\n")


def _read_cfg(path: Path) -> dict:
    cfg: dict[str, str] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            if ":" in line and not line.lstrip().startswith(("#", "[")):
                k, v = line.split(":", 1)
                cfg[k.strip()] = v.strip()
    return cfg


def read_rad(path) -> Intrinsics:
    """Read one Caltech/BlueC ``.rad`` file: ``K11 = ..`` to ``K33``, ``kc1 .. kc4``."""
    text = Path(path).read_text()
    vals = {m.group(1): float(m.group(2))
            for m in re.finditer(r"\b(K[1-3][1-3]|kc[1-4])\s*=\s*([-+0-9.eEinfa]+)", text)}
    missing = [k for k in [f"K{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)] + [f"kc{i}" for i in (1, 2, 3, 4)]
               if k not in vals]
    if missing:
        raise ValueError(f"{path}: missing {missing} (expected K11..K33 and kc1..kc4)")
    K = np.array([[vals[f"K{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)])
    dist = np.array([vals["kc1"], vals["kc2"], vals["kc3"], vals["kc4"], 0.0])
    return Intrinsics(K=K, dist=dist)


def read_mcsc(folder) -> Observations:
    """Import a MultiCamSelfCal folder (``points.dat``, ``IdMat.dat``, ``Res.dat``, ...).

    Every frame's single LED is one point (id 0). ``.rad`` files named by the cfg's ``Basename``
    plus the camera's 1-based index are read as known intrinsics when present. The cfg's
    ``Use-Nth-Frame`` is recorded in ``source`` but not applied (see Observations.every_nth_frame).
    """
    folder = Path(folder)
    need = ["points.dat", "IdMat.dat", "Res.dat"]
    missing = [n for n in need if not (folder / n).is_file()]
    if missing:
        raise ValueError(f"{folder}: not a MultiCamSelfCal folder, missing {missing}")
    pts = np.loadtxt(folder / "points.dat", ndmin=2)
    idm = np.loadtxt(folder / "IdMat.dat", ndmin=2)
    res = np.loadtxt(folder / "Res.dat", ndmin=2)
    n_cam = len(idm)
    if pts.shape[0] not in (3 * n_cam, 4 * n_cam) or pts.shape[1] != idm.shape[1]:
        raise ValueError(f"{folder}: points.dat is {pts.shape}, expected ({3 * n_cam}, {idm.shape[1]}) "
                         f"for {n_cam} cameras in IdMat.dat")
    if len(res) != n_cam:
        raise ValueError(f"{folder}: Res.dat has {len(res)} rows, expected {n_cam}")
    rows_per = pts.shape[0] // n_cam
    order = folder / "camera_order.txt"
    names = [l.strip() for l in order.read_text().splitlines() if l.strip()] if order.is_file() else []
    if len(names) != n_cam:
        names = [f"cam{i + 1}" for i in range(n_cam)]
    cfg = _read_cfg(folder / "multicamselfcal.cfg")
    base = cfg.get("Basename", "cam")
    intr = {}
    for i, n in enumerate(names):
        rad = folder / f"{base}{i + 1}.rad"
        if rad.is_file():
            it = read_rad(rad)
            it.width, it.height = int(res[i, 0]), int(res[i, 1])
            intr[n] = it
    n_frames = idm.shape[1]
    rows = []
    for c in range(n_cam):
        x = pts[rows_per * c]
        y = pts[rows_per * c + 1]
        seen = (idm[c] > 0.5) & np.isfinite(x) & np.isfinite(y)
        f = np.flatnonzero(seen)
        rows.append(np.stack([f, np.full(len(f), c), np.zeros(len(f)), x[f], y[f], np.full(len(f), np.nan)], axis=1))
    rows = np.concatenate(rows) if rows else np.zeros((0, 6))
    src = {"format": "mcsc", "path": str(folder), "frames": n_frames, "use_nth_frame": cfg.get("Use-Nth-Frame"),
           "rad_files": sorted(intr)}
    return _from_records(names, res[:, :2].astype(int), rows, [None] * n_frames, set(), src, intr)


def read_observations(path, *, format: str | None = None, static_ids=()) -> Observations:
    """Read observations from a MultiCamSelfCal folder (``mcsc``) or a JSON Lines file (``jsonl``).

    ``format`` None guesses: a folder is mcsc, a file is jsonl.
    """
    path = Path(path)
    fmt = format or ("mcsc" if path.is_dir() else "jsonl")
    if fmt not in ("mcsc", "jsonl"):
        raise ValueError(f"format must be 'mcsc' or 'jsonl', got {format!r}")
    if not path.exists():
        raise ValueError(f"observations not found: {path}")
    return read_mcsc(path) if fmt == "mcsc" else read_jsonl(path, static_ids=static_ids)

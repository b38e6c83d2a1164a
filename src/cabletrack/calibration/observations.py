"""A whole recording's multi-camera point observations, for the network's self-calibration.

An :class:`ObservationSet` holds every 2-D detection of a recording as one row of flat arrays
(camera index, point index, pixel coordinates, sigma): the form a bundle adjustment works on. A
*point* is one physical 3-D point: one LED in one frame (a moving LED or the receiver's LEDs,
identified by ``(frame, id)``), or one fixed target seen in every frame (identified by ``id``
alone, a *static* id: reference targets). Ids are strings (``T01``, ``led7``; integers read as
their decimal strings, :func:`cabletrack.exchange.targets.target_id`).

Sources:

- Frames (:class:`cabletrack.exchange.observations.Observations`, read from the observations
  JSON / JSON Lines of DESIGN.md by :func:`cabletrack.exchange.observations.read_observations`):
  :meth:`ObservationSet.from_frames`. Blobs without an id are usable only when their camera sees
  at most one id-less blob in that frame (a single LED wand); other id-less blobs cannot be matched
  across cameras, and blobs with a null coordinate cannot be used: both are counted as skipped.
  :meth:`ObservationSet.to_frames` gives the frames back (for the same writer).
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

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cabletrack.exchange.observations import NO_ID, Observations, read_observations
from cabletrack.exchange.targets import id_key, target_id

log = logging.getLogger(__name__)

__all__ = ["ObservationSet", "Intrinsics", "read_mcsc", "read_rad", "read_observation_set"]


@dataclass
class Intrinsics:
    """Known intrinsics of one camera: pinhole ``K`` (3, 3) [px] and OpenCV distortion (k1 k2 p1 p2 [k3])."""

    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    width: int | None = None
    height: int | None = None


@dataclass
class ObservationSet:
    """Flat table of a recording's 2-D observations of 3-D points by named cameras.

    Attributes
    ----------
    camera_names : list[str], length n_cam
    image_size : (n_cam, 2) int [px], width and height; 0 where unknown.
    cam : (n_obs,) int, camera index of each observation.
    point : (n_obs,) int, point index of each observation (0 .. n_points - 1).
    uv : (n_obs, 2) float [px], observed pixel coordinates.
    sigma_px : (n_obs,) float [px], standard deviation per axis (1 where not given).
    point_frame : (n_points,) int, frame index of each point (-1 for a static target).
    point_id : (n_points,) str, LED or target id of each point (``NO_ID``, the empty string, when
        the blob had none).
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
        pid = np.asarray(self.point_id)
        # integer ids (-1: none), as the simulators give them, read as their decimal strings
        self.point_id = np.where(pid >= 0, pid.astype(str), NO_ID) if pid.dtype.kind in "iu" else pid.astype(str)
        self.image_size = np.asarray(self.image_size, dtype=int).reshape(-1, 2)
        n = len(self.cam)
        for name in ("point", "uv", "sigma_px"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"ObservationSet.{name} has {len(getattr(self, name))} rows, expected {n} (one per observation)")
        if len(self.point_id) != len(self.point_frame):
            raise ValueError(f"ObservationSet.point_id has {len(self.point_id)} entries, expected {len(self.point_frame)} "
                             "(one per point)")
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

    @classmethod
    def from_frames(cls, frames, *, static_ids=(), camera_names=None, image_size=None, source=None,
                    intrinsics=None) -> "ObservationSet":
        """The recording of a sequence of frames (``Observations``, frame index = position).

        Parameters
        ----------
        frames : iterable of Observations.
        static_ids : ids of fixed targets: all their observations, in every frame, are one point.
        camera_names : optional order of the cameras (default: order of first appearance); a frame
            naming another camera raises ``ValueError``.
        image_size : optional dict name -> (width, height) [px].
        source : dict recorded as ``source`` (``skipped_blobs`` is added).
        intrinsics : optional dict name -> Intrinsics known with the recording.
        """
        names: list[str] = list(camera_names or [])
        index = {n: i for i, n in enumerate(names)}
        f_, c_, id_, uv_, s_, times = [], [], [], [], [], []
        skipped = 0
        for f, fr in enumerate(frames):
            times.append(fr.time)
            for name, uv in fr.uv.items():
                if name not in index:
                    if camera_names is not None:
                        raise ValueError(f"frame {f}: unknown camera {name!r}; expected one of {names}")
                    index[name] = len(names)
                    names.append(name)
                uv = np.asarray(uv, float).reshape(-1, 2)
                sig = np.asarray(fr.sigma_px.get(name, np.full(len(uv), np.nan)), float).reshape(-1)
                ids = np.asarray(fr.ids[name]).astype(str) if name in fr.ids else np.full(len(uv), NO_ID)
                if len(sig) != len(uv) or len(ids) != len(uv):
                    raise ValueError(f"frame {f}, camera {name!r}: sigma_px and ids must have one entry per blob ({len(uv)})")
                no_id = ids == NO_ID
                keep = np.all(np.isfinite(uv), axis=1) & ~(no_id & (no_id.sum() > 1))
                skipped += int(len(uv) - keep.sum())
                f_.append(np.full(int(keep.sum()), f))
                c_.append(np.full(int(keep.sum()), index[name]))
                id_.append(ids[keep])
                uv_.append(uv[keep])
                s_.append(sig[keep])
        if skipped:
            log.warning("%s: %d blobs were skipped (without identities in a camera with several such blobs, "
                        "or with a null coordinate)", (source or {}).get("path", "observations"), skipped)
        sizes = np.zeros((len(names), 2), dtype=int)
        for n, wh in (image_size or {}).items():
            if n in index:
                sizes[index[n]] = wh
        cat = (lambda a, empty: np.concatenate(a) if a else empty)
        return _build(names, sizes, cat(f_, np.zeros(0, int)), cat(c_, np.zeros(0, int)),
                      cat(id_, np.zeros(0, str)), cat(uv_, np.zeros((0, 2))), cat(s_, np.zeros(0)), times,
                      static_ids, {**(source or {}), "skipped_blobs": skipped}, intrinsics)

    def to_frames(self) -> list[Observations]:
        """The frames of this recording (static targets' observations go to frame 0), for
        :func:`cabletrack.exchange.observations.write_observations`."""
        n_frames = max(len(self.times), int(self.point_frame.max(initial=-1)) + 1, 1)
        pf = np.maximum(self.point_frame[self.point], 0)
        pid = self.point_id[self.point]
        frames = []
        for f in range(n_frames):
            fr = Observations(uv={}, sigma_px={}, ids={}, time=self.times[f] if f < len(self.times) else None)
            in_f = pf == f
            for c in np.unique(self.cam[in_f]):
                k = np.flatnonzero(in_f & (self.cam == c))
                name = self.camera_names[c]
                fr.uv[name] = self.uv[k]
                fr.sigma_px[name] = self.sigma_px[k]
                if np.any(pid[k] != NO_ID):
                    fr.ids[name] = pid[k]
            frames.append(fr)
        return frames

    def subset(self, keep: np.ndarray) -> "ObservationSet":
        """Observations with only the rows where ``keep`` (n_obs,) bool is true; points renumbered."""
        keep = np.asarray(keep, dtype=bool)
        used, new_point = np.unique(self.point[keep], return_inverse=True)
        return ObservationSet(list(self.camera_names), self.image_size.copy(), self.cam[keep], new_point,
                              self.uv[keep], self.sigma_px[keep], self.point_frame[used], self.point_id[used],
                              list(self.times), dict(self.intrinsics), dict(self.source))

    def every_nth_frame(self, n: int) -> "ObservationSet":
        """Keep the points of every n-th frame (and every static target)."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        pf = self.point_frame[self.point]
        return self.subset((pf < 0) | (pf % n == 0))

    def merge_repeated(self, *, reject_px: float = 2.0) -> "ObservationSet":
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
        return ObservationSet(list(self.camera_names), self.image_size.copy(), uk % self.n_cameras,
                              uk // self.n_cameras, uv, sig, self.point_frame.copy(), self.point_id.copy(),
                              list(self.times), dict(self.intrinsics), src)

    def static_point(self, target) -> int:
        """Index of the static point (fixed target) with that id (str, or int read as its string), or -1."""
        hit = np.flatnonzero((self.point_frame < 0) & (self.point_id == target_id(target)))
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


def _build(names, sizes, frame, cam, ids, uv, sigma, times, static_ids, source, intrinsics=None) -> ObservationSet:
    """An ObservationSet from one row per observation: frame (n,) int, cam (n,) int, ids (n,) str
    (``NO_ID`` none), uv (n, 2) [px], sigma (n,) [px] (NaN or non-positive: 1 px).

    Points are ordered by (frame, id) with static targets first (frame -1) and ids in
    :func:`~cabletrack.exchange.targets.id_key` order (integer ids by value).
    """
    ids = np.asarray(ids).astype(str)
    static = {target_id(i) for i in static_ids}
    is_static = np.isin(ids, sorted(static)) & (ids != NO_ID) if static else np.zeros(len(ids), bool)
    key_frame = np.where(is_static, -1, np.asarray(frame, int))
    u, inv = np.unique(ids, return_inverse=True)
    order = sorted(range(len(u)), key=lambda k: id_key(str(u[k])))
    names_sorted = u[order]
    rank_of_u = np.empty(len(u), int)
    rank_of_u[order] = np.arange(len(u))
    id_rank = rank_of_u[inv.ravel()]
    uniq, point = np.unique(np.stack([key_frame, id_rank], axis=1).reshape(-1, 2), axis=0, return_inverse=True)
    sigma = np.asarray(sigma, float)
    sigma = np.where(np.isfinite(sigma) & (sigma > 0), sigma, 1.0)
    point_id = names_sorted[uniq[:, 1]] if len(uniq) else np.zeros(0, str)
    return ObservationSet(list(names), np.asarray(sizes, dtype=int).reshape(-1, 2), np.asarray(cam, int),
                          point.ravel(), uv, sigma, uniq[:, 0], point_id, list(times), dict(intrinsics or {}),
                          dict(source))


def _from_records(names, sizes, rows, times, static_ids, source, intrinsics=None) -> ObservationSet:
    """Build from numeric rows (frame, cam, id, x, y, sigma), integer ids (-1: none), as the
    simulators and the MultiCamSelfCal import produce them."""
    rows = np.asarray(rows, dtype=float).reshape(-1, 6)
    num = rows[:, 2].astype(int)
    ids = np.where(num >= 0, num.astype(str), NO_ID)
    return _build(names, sizes, rows[:, 0].astype(int), rows[:, 1].astype(int), ids, rows[:, 3:5], rows[:, 5],
                  times, static_ids, source, intrinsics)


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


def read_mcsc(folder) -> ObservationSet:
    """Import a MultiCamSelfCal folder (``points.dat``, ``IdMat.dat``, ``Res.dat``, ...).

    Every frame's single LED is one point (id 0). ``.rad`` files named by the cfg's ``Basename``
    plus the camera's 1-based index are read as known intrinsics when present. The cfg's
    ``Use-Nth-Frame`` is recorded in ``source`` but not applied (see ObservationSet.every_nth_frame).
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


def read_observation_set(path, *, format: str | None = None, static_ids=(), camera_names=None,
                         image_size=None) -> ObservationSet:
    """A recording from a MultiCamSelfCal folder (``mcsc``) or an observations JSON / JSON Lines file
    (``jsonl``: :func:`cabletrack.exchange.observations.read_observations`, then
    :meth:`ObservationSet.from_frames` with ``static_ids``, ``camera_names``, ``image_size``).

    ``format`` None guesses: a folder is mcsc, a file is jsonl.
    """
    path = Path(path)
    fmt = format or ("mcsc" if path.is_dir() else "jsonl")
    if fmt not in ("mcsc", "jsonl"):
        raise ValueError(f"format must be 'mcsc' or 'jsonl', got {format!r}")
    if not path.exists():
        raise ValueError(f"observations not found: {path}")
    if fmt == "mcsc":
        return read_mcsc(path)
    return ObservationSet.from_frames(read_observations(path), static_ids=static_ids, camera_names=camera_names,
                                      image_size=image_size, source={"format": "jsonl", "path": str(path)})

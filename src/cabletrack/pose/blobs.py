"""The blobs of one frame as the identification takes them: checked against the cameras and flattened.

Blobs of unknown cameras raise; blobs that cannot be LEDs (not finite, outside the image, an id
the layout does not have) are dropped and counted by reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from cabletrack.camera.models import camera_set
from cabletrack.exchange.observations import Observations
from cabletrack.pose.kernels import check_blobs
from cabletrack.pose.layout import LedLayout



@dataclass
class Blobs:
    """The valid blobs of one frame, flattened over cameras (after input checks)."""

    camera_index: np.ndarray        # (n,) int
    uv: np.ndarray                  # (n, 2) [px]
    sigma_px: np.ndarray            # (n,) [px]
    ids: np.ndarray                 # (n,) int, the LED's row in the layout, -1 unknown
    rejected: dict = field(default_factory=dict)   # reason -> count

    def of_camera(self, c: int) -> np.ndarray:
        return np.flatnonzero(self.camera_index == c)

    def by_camera(self):
        """The blobs grouped by camera, for the compiled kernels (computed once): (order (n,) the
        blob rows sorted by camera (stable), cameras (k,) with blobs ascending, offsets (k + 1,)
        into ``order`` of each camera's blobs, uv (n, 2) in that order)."""
        g = self.__dict__.get("_by_camera")
        if g is None:
            order = np.argsort(self.camera_index, kind="stable")
            cams, first = np.unique(self.camera_index[order], return_index=True)
            g = (order, cams.astype(np.int64), np.append(first, len(order)).astype(np.int64),
                 np.ascontiguousarray(self.uv[order], dtype=float))
            self.__dict__["_by_camera"] = g
        return g


def _joined(parts, ks, fill, dtype) -> np.ndarray:
    """The per-camera arrays ``parts`` (None: ``fill`` for that camera's ks blobs) as one (n,)."""
    if all(p is None for p in parts):
        return np.full(sum(ks), fill, dtype)
    return np.concatenate([np.full(k, fill, dtype) if p is None else np.asarray(p, dtype) for p, k in zip(parts, ks)])


def blobs_from_observations(cameras: Sequence, observations: Observations, sigma_px: float,
                            layout: LedLayout) -> Blobs:
    """Check a frame's blobs against the cameras and flatten them, ids as rows of ``layout``.

    Unknown camera names raise ``ValueError``; NaN blobs and blobs outside the image are dropped and
    counted in ``rejected`` (they cannot be LEDs), as are blobs whose id is not in the layout.
    """
    names = {c.name: i for i, c in enumerate(cameras)}
    unknown = sorted(set(observations.uv) - set(names))
    if unknown:
        raise ValueError(f"unknown camera name(s) {unknown} in the observations; the cameras are {sorted(names)}")
    rejected: dict[str, int] = {}
    if not observations.uv:
        return Blobs(np.zeros(0, int), np.zeros((0, 2)), np.zeros(0), np.zeros(0, int), rejected)
    cam, uvs, sig, ids = [], [], [], []
    for name, uv in observations.uv.items():
        uv = np.asarray(uv, float).reshape(-1, 2)
        k = len(uv)
        s = observations.sigma_px.get(name)
        s = None if s is None else np.asarray(s, float).reshape(-1)
        d = layout.row_of(observations.ids[name]) if name in observations.ids else None
        if s is not None and len(s) != k or d is not None and len(d) != k:
            raise ValueError(f"camera {name!r}: sigma_px/ids must have one entry per blob ({k})")
        cam.append(names[name])
        uvs.append(uv)
        sig.append(s)
        ids.append(d)
    # the checks at once over the frame's blobs (unknown sigmas NaN, unknown ids -1), compiled
    ks = [len(u) for u in uvs]
    ci = np.repeat(np.array(cam, np.int64), ks)
    uv = np.ascontiguousarray(np.concatenate(uvs))
    s = _joined(sig, ks, np.nan, float)
    d = _joined(ids, ks, -1, np.int64)
    keep, s, n_nan, n_out, n_id = check_blobs(ci, uv, s, d, camera_set(cameras).size, float(sigma_px))
    if n_nan or n_out or n_id:
        for reason, m in (("not finite", n_nan), ("outside the image", n_out), ("unknown LED id", n_id)):
            if m:
                rejected[reason] = int(m)
        ci, uv, s, d = ci[keep], uv[keep], s[keep], d[keep]
    out = Blobs(ci, uv, s, d, rejected)
    if not rejected and all(a < b for a, b in zip(cam, cam[1:])):
        # cameras in ascending order, none dropped: ``by_camera``'s grouping is the concatenation
        off = np.cumsum([0] + [k for k in ks if k]).astype(np.int64)
        out.__dict__["_by_camera"] = (np.arange(len(ci)), np.array([c for c, k in zip(cam, ks) if k], np.int64),
                                      off, uv)
    return out

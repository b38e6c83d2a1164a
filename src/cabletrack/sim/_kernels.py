"""Compiled (numba) arithmetic of the fast-mode observations (``sim.observations``).

``camera_blobs``: one camera's blobs from the draws made for it (the draws stay in numpy, in their
order, so the seeded streams are those of the numpy code): the visible LEDs' images plus their
noise, the spurious blobs (uniform over the image, or near the mean image of the projectable LEDs,
clipped to the image), then the blobs inside the image, in that order. The same arithmetic as the
numpy code it replaced, operation for operation (the mean is a sequential sum over the rows, as
``np.nanmean`` makes it for an (m, 2) array), so the blobs are the same to the bit.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def camera_blobs(uv, idx, noise, far_r, sx, sy, off, W, H):
    """uv (m, 2) the camera's LED images [px] (NaN where not projectable); idx (n,) the LEDs seen;
    noise (n, 2) their centroid noise [px]; far_r (s,) uniform draws (< 0.5: the spurious blob is
    uniform over the image); sx, sy (s,) its uniform position [px]; off (s, 2) its offset from the
    LEDs' mean image [px], or (0, 2) when no LED is projectable (then all are uniform); W, H the
    image size [px]. Returns pts (q, 2) [px] and truth (q,) (LED index, -1 spurious), q <= n + s."""
    n, s = idx.shape[0], sx.shape[0]
    pts = np.empty((n + s, 2))
    truth = np.empty(n + s, np.int64)
    for i in range(n):
        pts[i, 0] = uv[idx[i], 0] + noise[i, 0]
        pts[i, 1] = uv[idx[i], 1] + noise[i, 1]
        truth[i] = idx[i]
    if s:
        near = off.shape[0] > 0
        cx = cy = 0.0
        if near:  # np.nanmean over the rows whose u is finite
            nx = ny = 0
            for j in range(uv.shape[0]):
                if np.isfinite(uv[j, 0]):
                    cx += uv[j, 0]
                    nx += 1
                    if not np.isnan(uv[j, 1]):
                        cy += uv[j, 1]
                        ny += 1
            cx = cx / nx
            cy = cy / ny if ny else np.nan
        for j in range(s):
            if near and not far_r[j] < 0.5:
                x, y = cx + off[j, 0], cy + off[j, 1]
            else:
                x, y = sx[j], sy[j]
            pts[n + j, 0] = min(max(x, 0.0), W - 1)
            pts[n + j, 1] = min(max(y, 0.0), H - 1)
            truth[n + j] = -1
    q = 0
    for i in range(n + s):
        x, y = pts[i, 0], pts[i, 1]
        if x > -0.5 and x < W - 0.5 and y > -0.5 and y < H - 0.5:
            pts[q, 0], pts[q, 1], truth[q] = x, y, truth[i]
            q += 1
    return pts[:q], truth[:q]

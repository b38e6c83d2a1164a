"""Least-squares alignment of corresponding point sets: the similarity (Umeyama) and the rigid motion (Kabsch).

``dst ~ s R src + t`` in the least-squares sense, in closed form from the SVD of the
cross-covariance [1, Eqs. 38-42]; with ``s = 1`` it is Kabsch's solution [2] with Umeyama's sign
correction, so the result is always a rotation (det +1), also when the data hold a reflection.
Batched over leading axes. Frames and notation: docs/conventions.md.

References
----------
[1] S. Umeyama, "Least-squares estimation of transformation parameters between two point patterns",
    IEEE Trans. PAMI 13(4), 376-380, 1991. doi:10.1109/34.88573
[2] W. Kabsch, "A solution for the best rotation to relate two sets of vectors", Acta Cryst. A32,
    922-923, 1976. doi:10.1107/S0567739476001873
"""

from __future__ import annotations

import numpy as np

__all__ = ["umeyama", "kabsch"]

_DEGENERATE = ("raise", "nan", "ignore")
# rank(cross-covariance) < 2 (all points on one line, or coincident): the rotation about that line is
# free. Relative to the largest singular value, so the test does not depend on the unit.
_RCOND = 1e-10


def umeyama(src, dst, *, with_scale: bool = True, degenerate: str = "raise"):
    """Least-squares similarity ``dst ~ s R src + t`` [1, Eqs. 40-42].

    Parameters
    ----------
    src, dst : (..., n, 3) corresponding points, n >= 3, not all on one line [any length unit].
    with_scale : fit s (else s = 1: the rigid motion, Kabsch).
    degenerate : what to do where the points lie on one line or coincide (the rotation about the line
        is then not determined): 'raise' a ValueError, give 'nan' for that set's s, R and t, or
        'ignore' (return the SVD's rotation; for callers that check the fit themselves).

    Returns
    -------
    s : (...) scale [1] (a float for a single set); R : (..., 3, 3) rotation, det +1;
    t : (..., 3) translation [unit of dst].
    """
    if degenerate not in _DEGENERATE:
        raise ValueError(f"degenerate must be one of {_DEGENERATE}, got {degenerate!r}")
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    if src.shape != dst.shape or src.ndim < 2 or src.shape[-1] != 3 or src.shape[-2] < 3:
        raise ValueError(f"src and dst must both be (n >= 3, 3), got {src.shape} and {dst.shape}")
    n = src.shape[-2]
    mu_s, mu_d = src.mean(axis=-2), dst.mean(axis=-2)
    a, b = src - mu_s[..., None, :], dst - mu_d[..., None, :]
    C = np.einsum("...ki,...kj->...ij", b, a) / n  # [1], Eq. 38
    U, D, Vt = np.linalg.svd(C)
    S = np.ones(D.shape)
    S[..., 2] = np.where(np.linalg.det(U) * np.linalg.det(Vt) < 0, -1.0, 1.0)  # [1], Eq. 39
    R = (U * S[..., None, :]) @ Vt  # [1], Eq. 40
    if with_scale:
        var_s = np.mean(np.sum(a * a, axis=-1), axis=-1)
        s = np.sum(D * S, axis=-1) / var_s  # [1], Eq. 42
    else:
        s = np.ones(D.shape[:-1])
    t = mu_d - s[..., None] * np.einsum("...ij,...j->...i", R, mu_s)  # [1], Eq. 41
    bad = ~(D[..., 1] > _RCOND * D[..., 0])
    if degenerate != "ignore" and np.any(bad):
        if degenerate == "raise":
            where = "" if bad.ndim == 0 else f" (sets {np.flatnonzero(bad.ravel()).tolist()[:10]})"
            raise ValueError(f"the points lie on one line or coincide{where}: the rotation about the line is free")
        s = np.where(bad, np.nan, s)
        R = np.where(bad[..., None, None], np.nan, R)
        t = np.where(bad[..., None], np.nan, t)
    if src.ndim == 2:
        return float(s), R, t
    return s, R, t


def kabsch(src, dst, *, degenerate: str = "raise"):
    """Least-squares rigid motion ``dst ~ R src + t`` [2] (Umeyama with s = 1).

    src, dst : (..., n, 3), n >= 3 not all on one line. Returns R (..., 3, 3) det +1 and t (..., 3).
    ``degenerate`` as in :func:`umeyama`.
    """
    _, R, t = umeyama(src, dst, with_scale=False, degenerate=degenerate)
    return R, t

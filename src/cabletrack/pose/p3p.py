"""Vectorised minimal solver: the pose from three 2D-3D correspondences (P3P), Grunert's method.

Grunert's formulation [1] as reviewed by Haralick et al. [2, sec. 2.1]: with unit rays j1, j2, j3,
the points' mutual distances a = |P2-P3|, b = |P1-P3|, c = |P1-P2| and the ray angles
cos(alpha) = j2.j3, cos(beta) = j1.j3, cos(gamma) = j1.j2, the distances s_i along the rays satisfy
three laws of cosines; with s2 = u s1, s3 = v s1 they reduce to one quartic in v [2, Eq. 9-10],
solved here for a whole batch at once through the eigenvalues of its companion matrices, then
polished by Newton steps. The pose follows from the three points in both frames (Kabsch [3]).

References
----------
[1] J. A. Grunert, "Das Pothenotische Problem in erweiterter Gestalt nebst Bemerkungen ueber seine
    Anwendung in der Geodaesie", Grunerts Archiv fuer Mathematik und Physik 1, 238-248, 1841.
[2] R. M. Haralick, C.-N. Lee, K. Ottenberg, M. Noelle, "Review and analysis of solutions of the
    three point perspective pose estimation problem", IJCV 13(3), 331-356, 1994.
[3] W. Kabsch, "A solution for the best rotation to relate two sets of vectors", Acta Cryst. A32,
    922-923, 1976.
"""

from __future__ import annotations

import numpy as np

from cabletrack.geometry.alignment import kabsch


def p3p(rays: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All poses ``T_C_X`` that map three points onto three camera rays, for a batch.

    Parameters
    ----------
    rays : (N, 3, 3) unit bearing vectors in the camera frame (row i: the ray of point i).
    points : (N, 3, 3) the points in their own frame X [m].

    Returns
    -------
    R (N, 4, 3, 3), t (N, 4, 3) [m], ok (N, 4) bool: up to four real solutions per problem with the
    points in front of the camera; entries with ``ok`` False are garbage.
    """
    j = np.asarray(rays, float)
    P = np.asarray(points, float)
    N = len(j)
    a2 = np.sum((P[:, 1] - P[:, 2]) ** 2, -1)
    b2 = np.sum((P[:, 0] - P[:, 2]) ** 2, -1)
    c2 = np.sum((P[:, 0] - P[:, 1]) ** 2, -1)
    ca = np.sum(j[:, 1] * j[:, 2], -1)
    cb = np.sum(j[:, 0] * j[:, 2], -1)
    cg = np.sum(j[:, 0] * j[:, 1], -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (a2 - c2) / b2
        p = (a2 + c2) / b2
        # [2], Eq. 10 (Grunert's quartic coefficients)
        A4 = (q - 1) ** 2 - 4 * c2 / b2 * ca**2
        A3 = 4 * (q * (1 - q) * cb - (1 - p) * ca * cg + 2 * c2 / b2 * ca**2 * cb)
        A2 = 2 * (q**2 - 1 + 2 * q**2 * cb**2 + 2 * (b2 - c2) / b2 * ca**2 - 4 * p * ca * cb * cg
                  + 2 * (b2 - a2) / b2 * cg**2)
        A1 = 4 * (-q * (1 + q) * cb + 2 * a2 / b2 * cg**2 * cb - (1 - p) * ca * cg)
        A0 = (1 + q) ** 2 - 4 * a2 / b2 * cg**2
    coef = np.stack([A4, A3, A2, A1, A0], axis=-1)
    good = np.all(np.isfinite(coef), axis=-1) & (np.abs(A4) > 1e-14)
    coef = np.where(good[:, None], coef, np.array([1.0, 0, 0, 0, -1.0]))
    c = coef[:, 1:] / coef[:, :1]
    Cm = np.zeros((N, 4, 4))
    Cm[:, 0, :] = -c
    Cm[:, 1, 0] = Cm[:, 2, 1] = Cm[:, 3, 2] = 1.0
    roots = np.linalg.eigvals(Cm)
    # loose: near-double roots come out as complex pairs; the triangle check below filters
    real = np.abs(roots.imag) < 1e-2 * (1 + np.abs(roots.real))
    v = roots.real
    for _ in range(2):  # Newton polish on the quartic
        f = (((coef[:, :1] * v + coef[:, 1:2]) * v + coef[:, 2:3]) * v + coef[:, 3:4]) * v + coef[:, 4:5]
        df = ((4 * coef[:, :1] * v + 3 * coef[:, 1:2]) * v + 2 * coef[:, 2:3]) * v + coef[:, 3:4]
        v = v - np.where(np.abs(df) > 1e-14, f / np.where(np.abs(df) > 1e-14, df, 1.0), 0.0)
    q_ = q[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = ((-1 + q_) * v**2 - 2 * q_ * cb[:, None] * v + 1 + q_) / (2 * (cg[:, None] - v * ca[:, None]))
        s1 = np.sqrt(b2[:, None] / (1 + v**2 - 2 * v * cb[:, None]))
        # Where the formula for u is 0/0 (cos gamma = v cos alpha, e.g. symmetric views), take u from
        # the c-equation s1^2 (1 + u^2 - 2 u cos gamma) = c^2 instead, the root that fits the a-equation.
        disc = np.sqrt(np.maximum(cg[:, None] ** 2 - 1 + c2[:, None] / s1**2, 0.0))
        cands = np.stack([u, cg[:, None] + disc, cg[:, None] - disc], axis=0)
        resid = np.abs(s1**2 * (cands**2 + v**2 - 2 * cands * v * ca[:, None]) - a2[:, None])
        resid = np.where(np.isfinite(resid), resid, np.inf)
        u = np.take_along_axis(cands, np.argmin(resid, axis=0)[None], axis=0)[0]
    s2, s3 = u * s1, v * s1
    ok = good[:, None] & real & np.isfinite(s1) & np.isfinite(u) & (s1 > 0) & (s2 > 0) & (s3 > 0)
    S = np.stack([s1, s2, s3], axis=-1)                        # (N, 4, 3)
    S = np.where(ok[..., None], S, 1.0)
    Xc = S[..., None] * j[:, None, :, :]                        # (N, 4, 3, 3)
    # spurious and failed roots are rejected below by the triangle test, so degenerate sets need no check here
    R, t = kabsch(np.broadcast_to(P[:, None], Xc.shape).reshape(-1, 3, 3), Xc.reshape(-1, 3, 3), degenerate="ignore")
    R = R.reshape(N, 4, 3, 3)
    t = t.reshape(N, 4, 3)
    # Reject solutions whose distances do not reproduce the triangle (spurious roots).
    Xr = np.einsum("nsij,nkj->nski", R, P) + t[:, :, None, :]
    ok &= np.max(np.linalg.norm(Xr - Xc, axis=-1), axis=-1) < 1e-3 * np.sqrt(np.maximum(b2, 1e-12))[:, None]
    return R, t, ok

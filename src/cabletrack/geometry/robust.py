"""Robust losses for iteratively reweighted least squares, one return order: ``(rho, weight)``.

For squared whitened residual norms ``s2`` (an observation's ``|r / sigma|^2``) and the scale
``c`` [sigma] where the loss turns, ``rho(s2)`` replaces ``s2`` in the cost and the IRLS weight
is ``w = d rho / d s2`` (so that ``d cost / d r = w r``) [1], [2]:

    linear   rho = s2                              w = 1
    huber    rho = s2 (s <= c), 2 c s - c^2        w = 1, c / s
    soft_l1  rho = 2 c^2 (sqrt(1 + s2 / c^2) - 1)  w = 1 / sqrt(1 + s2 / c^2)
    cauchy   rho = c^2 log(1 + s2 / c^2)           w = 1 / (1 + s2 / c^2)

(the scaling of scipy.optimize.least_squares's ``loss`` and ``f_scale``).

References
----------
[1] P. J. Huber, "Robust Statistics", Wiley, 1981.
[2] B. Triggs, P. McLauchlan, R. Hartley, A. Fitzgibbon, "Bundle adjustment - a modern
    synthesis", Vision Algorithms: Theory and Practice, LNCS 1883, 2000, Sec. 3.
"""

from __future__ import annotations

import numpy as np

LOSSES = ("linear", "huber", "soft_l1", "cauchy")
__all__ = ["LOSSES", "robust_loss"]


def robust_loss(s2, loss: str, c: float) -> tuple[np.ndarray, np.ndarray]:
    """``(rho, weight)`` (n,) of squared whitened residual norms s2 (n,) [1], scale c [sigma]."""
    s2 = np.asarray(s2, dtype=float)
    if loss == "linear":
        return s2, np.ones_like(s2)
    if loss == "huber":
        s = np.sqrt(s2)
        inl = s <= c
        return np.where(inl, s2, 2 * c * s - c * c), np.where(inl, 1.0, c / np.maximum(s, 1e-300))
    if loss == "cauchy":
        return c * c * np.log1p(s2 / c**2), 1.0 / (1.0 + s2 / c**2)
    if loss == "soft_l1":
        z = s2 / c**2
        return 2 * c * c * (np.sqrt(1 + z) - 1), 1.0 / np.sqrt(1 + z)
    raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")

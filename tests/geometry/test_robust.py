"""Robust losses: rho at the published forms, the weight is d rho / d s2 (central differences), one return order."""

import numpy as np
import pytest

from cabletrack.geometry import LOSSES, robust_loss


@pytest.mark.parametrize("loss", LOSSES)
@pytest.mark.parametrize("c", [0.7, 1.5, 3.0])
def test_weight_is_the_derivative_of_rho(loss, c):
    s2 = np.concatenate([np.geomspace(1e-6, 100, 60), [c * c * 0.99, c * c * 1.01]])
    rho, w = robust_loss(s2, loss, c)
    h = np.minimum(1e-4 * np.maximum(s2, 1.0), 0.5 * s2)  # rounding below the tolerance, s2 - h > 0
    num = (robust_loss(s2 + h, loss, c)[0] - robust_loss(s2 - h, loss, c)[0]) / (2 * h)
    np.testing.assert_allclose(w, num, rtol=1e-6, atol=1e-8)
    # every loss is the least-squares cost for small residuals
    r0, w0 = robust_loss(np.array([1e-10]), loss, c)
    assert r0[0] == pytest.approx(1e-10, rel=1e-6) and w0[0] == pytest.approx(1.0, rel=1e-6)


def test_huber_published_form_and_unknown_loss():
    rho, w = robust_loss(np.array([4.0, 16.0]), "huber", 3.0)  # s = 2 (inside), 4 (outside)
    np.testing.assert_allclose(rho, [4.0, 2 * 3 * 4 - 9])
    np.testing.assert_allclose(w, [1.0, 0.75])
    with pytest.raises(ValueError, match="tukey"):
        robust_loss(np.ones(1), "tukey", 1.0)

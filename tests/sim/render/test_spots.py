"""Tests of cabletrack.sim.render.spots: a pixel-integrated spot keeps its flux and its centre."""

from __future__ import annotations

import numpy as np
import pytest

from cabletrack.sim.render import add_spot


def test_add_spot_integrates_to_the_flux_and_centres_on_the_point():
    img = np.zeros((60, 60))
    add_spot(img, 30.3, 25.8, 1000.0, 0.9, halo_fraction=0.05, halo_sigma=3.0)
    assert img.sum() == pytest.approx(1000.0, rel=1e-6)
    yy, xx = np.mgrid[:60, :60]
    assert (img * xx).sum() / img.sum() == pytest.approx(30.3, abs=1e-6)
    assert (img * yy).sum() / img.sum() == pytest.approx(25.8, abs=1e-6)

"""Fixtures of the pose tests: ring layouts (the mosaic-30m cameras, layout and a typical pose are in
tests/conftest.py, shared with the sim tests)."""

import numpy as np
import pytest

from cabletrack.pose import LedLayout


def ring_layout(layout, n=8, radius_m=0.55, z_m=2.1, offsets_deg=None):
    """Two rings of ``n`` LEDs at z = +-z_m [m], the lower one offset half a step, pointing outward,
    with the body of ``layout``; ``offsets_deg`` (2n,) moves each LED along its ring [deg]. With no
    offsets: the first mosaic-30m layout (n = 8), symmetric under 2n rotations."""
    k = np.arange(n)
    th = np.radians(np.concatenate([360.0 / n * k, 360.0 / n * (k + 0.5)]))
    if offsets_deg is not None:
        th = th + np.radians(offsets_deg)
    z = np.concatenate([np.full(n, z_m), np.full(n, -z_m)])
    P = np.stack([radius_m * np.cos(th), radius_m * np.sin(th), z], axis=1)
    D = np.stack([np.cos(th), np.sin(th), np.zeros(2 * n)], axis=1)
    return LedLayout(P, D, np.full(2 * n, np.radians(60.0)), np.arange(2 * n), layout.body_radius_m,
                     layout.body_half_length_m)


@pytest.fixture(scope="session")
def make_rings(layout):
    """``ring_layout`` with the body of the mosaic-30m receiver."""
    return lambda **kw: ring_layout(layout, **kw)


@pytest.fixture(scope="session")
def symmetric_layout(layout):
    """The first mosaic-30m LED layout: two regular rings of 8, offset half a step."""
    return ring_layout(layout)

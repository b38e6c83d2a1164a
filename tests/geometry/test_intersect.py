"""Tests of cabletrack.geometry.intersect: segment against a solid cylinder, analytic cases and sampling."""

import numpy as np

from cabletrack.geometry.intersect import segment_hits_cylinder

R, H = 0.4, 2.0  # radius and half length [m]


def test_analytic_cases():
    cases = [  # (a, b, hits, why)
        ([1.0, 0, 0], [-1.0, 0, 0], True, "through the axis"),
        ([1.0, 0.5, 0], [-1.0, 0.5, 0], False, "beside it (0.5 > r)"),
        ([1.0, 0, 0], [0.6, 0, 0], False, "stopping short of the surface"),
        ([0, 0, 3], [0, 0, -3], True, "along the axis through both caps"),
        ([0.3, 0, 3], [0.3, 0, 1.9], True, "parallel to the axis, entering through the top cap"),
        ([0.5, 0, 2.1], [0.5, 0, -2.1], False, "parallel to the axis, outside the radius"),
        ([0.3, 0, 2.5], [0.3, 0, 2.1], False, "ending just above the cap"),
        ([1.0, 0, 2.1], [-1.0, 0, 2.1], False, "over the top cap, 0.1 m above it"),
        ([1.0, 0, 1.9], [-1.0, 0, 1.9], True, "across just below the top cap"),
        ([1.0, 0, 2.5], [-1.0, 0, 1.5], True, "diagonal through the cap's edge region"),
        ([0.4, 0, 0], [1.0, 0, 0], False, "leaving the surface outward (an LED on the body)"),
        ([0.4, 0, 0], [-1.0, 0, 0], True, "leaving the surface inward, through the body"),
    ]
    a = np.array([c[0] for c in cases], float)
    b = np.array([c[1] for c in cases], float)
    got = segment_hits_cylinder(a, b, R, H)
    for g, c in zip(got, cases):
        assert g == c[2], c[3]
    # reversed segments give the same answer
    np.testing.assert_array_equal(segment_hits_cylinder(b, a, R, H), got)


def test_touching_segments_do_not_hit():
    """Touching is not crossing: a chord of zero length, tangent to the side or through the rim."""
    assert not segment_hits_cylinder([1.0, R, 0], [-1.0, R, 0], R, H)      # tangent to the side
    # through the top rim's point (0.5, 0, 2) only, from outside the radius below the cap to above
    # it (every number exact in binary: the chord is exactly [0.5, 0.5] in the segment's parameter)
    assert not segment_hits_cylinder([1.5, 0, 1.0], [-0.5, 0, 3.0], 0.5, 2.0)
    assert segment_hits_cylinder([1.5, 0, 1.0], [-0.5, 0, 2.9], 0.5, 2.0)  # a little lower: it cuts the rim


def test_against_dense_sampling():
    """Independent truth: a segment hits when a dense sample of its interior lies inside the solid."""
    rng = np.random.default_rng(3)
    a = rng.uniform(-1.5, 1.5, (2000, 3)) * [1, 1, 2.5]
    b = rng.uniform(-1.5, 1.5, (2000, 3)) * [1, 1, 2.5]
    t = np.linspace(1e-6, 1 - 1e-6, 4001)
    p = a[:, None] + t[None, :, None] * (b - a)[:, None]
    inside = (np.hypot(p[..., 0], p[..., 1]) < R) & (np.abs(p[..., 2]) < H)
    sampled = inside.any(axis=1)
    got = segment_hits_cylinder(a, b, R, H)
    # sampling can miss only chords shorter than the sampling step: allow a few disagreements, all
    # of them hits the sampling missed
    disagree = got != sampled
    assert np.all(got[disagree]) and disagree.sum() <= 5
    assert 400 < sampled.sum() < 1600  # both outcomes well represented


def test_broadcasting_shapes():
    a = np.zeros((4, 1, 3)) + [1.0, 0, 0]
    b = np.zeros((1, 5, 3)) + [-1.0, 0, 0]
    assert segment_hits_cylinder(a, b, R, H).shape == (4, 5)

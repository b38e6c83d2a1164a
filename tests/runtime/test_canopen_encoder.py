"""The winch encoder through the drum: counts of one full first-layer turn, the outer layer's speed scale,
and the round trip lengths -> counts -> lengths (the master and the twin's nodes share this class)."""

import math

import numpy as np

from cabletrack.plant import load_plant
from cabletrack.runtime.canopen.encoder import DrumEncoder


def test_counts_of_lengths_on_the_layered_drum():
    plant = load_plant("mosaic-30m")
    enc = DrumEncoder(plant, 4096)
    r0, p = float(plant.winch.drum_radius_m), float(plant.winch.layer_pitch_m)
    # the longest cable leaves the dead turns on the first layer: one turn more pays out 2 pi r0
    L = float(plant.cable.length_max_m)
    assert math.isclose(enc.counts_of_length(L) - enc.counts_of_length(L - 2 * math.pi * r0), 4096, abs_tol=1e-9)
    # the shortest cable leaves the second layer on: the speed scale is its radius, r0 + p
    assert math.isclose(enc.counts_per_m_outer, 4096 / (2 * math.pi * (r0 + p)), rel_tol=1e-12)
    lengths = np.linspace(float(plant.cable.length_min_m), L, 97)
    np.testing.assert_allclose(enc.length_of_counts(enc.counts_of_length(lengths)), lengths, atol=1e-12)
    np.testing.assert_allclose(enc.angle_of_counts(enc.counts_of_angle([0.5, -2.0])), [0.5, -2.0], atol=1e-15)

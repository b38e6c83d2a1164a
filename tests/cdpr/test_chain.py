"""The chain's elements and their effect on the cable lengths (cdpr.chain)."""

import copy

import numpy as np
import pytest

from cabletrack.cdpr import inverse_kinematics
from cabletrack.cdpr.chain import ELEMENTS, chain_effects
from cabletrack.cdpr.drum import drum_from_plant
from cabletrack.plant import plant_from_dict


@pytest.fixture(scope="module")
def effects(mosaic, pose_typical):
    return chain_effects(mosaic, pose_typical, pose_errors=False)


def test_elements_by_their_definitions(mosaic, pose_typical, effects):
    c = effects
    full = inverse_kinematics(mosaic, pose_typical, towers="compliant")
    rigid = inverse_kinematics(mosaic, pose_typical)
    assert np.allclose(c.dL["towers"][0], full.unstretched_lengths - rigid.unstretched_lengths, atol=1e-12)
    ea = mosaic.cable.ea_n
    assert np.allclose(c.dL["stretch"][0], -full.chord_lengths * full.tensions / (ea + full.tensions))
    assert np.all(c.dL["stretch"] < 0) and np.all(c.dL["sag"] > 0) and np.all(c.dL["towers"] < 0)
    # the lead to the upper exits is 20 m, to the lower 10 m; 2 % friction on it
    lead = np.where([n.endswith("upper") for n in c.names], 20.0, 10.0)
    assert np.allclose(c.dL["friction"][0], 0.02 * full.tension_exit * lead / ea)
    assert np.all(np.isnan(c.pose_error_m["towers"]))


def test_drum_layering_matters_only_across_layers(mosaic, effects):
    c = effects
    boundary = (2 * np.pi * 0.15 * 3 + 35.0) - 2 * np.pi * 0.15 * 20  # where the second layer ends
    assert np.all(c.home_lengths_m > boundary)  # homed on the first layer
    same = c.lengths_m[0] > boundary
    assert np.all(np.abs(c.dL["drum"][0][same]) < 1e-9)
    # across: below the boundary each radian hauls in r1 instead of r0
    r0, r1 = 0.15, 0.15 + 0.0139
    expected = (boundary - c.lengths_m[0]) * (r1 - r0) / r0  # a constant r0 over-reels below the boundary
    assert np.allclose(c.dL["drum"][0][~same], expected[~same], atol=1e-9)
    assert drum_from_plant(mosaic).layered


def test_a_plant_without_the_data_has_those_elements_zero(mosaic, pose_typical):
    d = copy.deepcopy(mosaic.model_dump())
    for t in d["towers"]:
        t["structure"] = None
    d["winch"].update(turns_per_layer=None, layer_pitch_m=None, torsional_stiffness_n_m_per_rad=None)
    c = chain_effects(plant_from_dict(d), pose_typical, pose_errors=True)
    for k in ("towers", "drum", "torsion"):
        assert np.all(c.dL[k] == 0) and np.all(c.pose_error_m[k] == 0)
    assert set(c.dL) == set(ELEMENTS)
    assert 0 < c.pose_error_m["lead"][0] < 0.2

"""The plant description: presets load, wrong files are refused with messages a user can act on."""

import copy
import tomllib

import numpy as np
import pytest

from cabletrack.plant import PRESETS, PlantError, load_plant, plant_from_dict, preset_text


@pytest.fixture
def mosaic_dict():
    return tomllib.loads(preset_text("mosaic-30m"))


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load_and_document_every_top_level_assumption(name):
    p = load_plant(name)
    assert p.name == name
    documented = set(p.facts) | set(p.assumptions)
    # Every top-level table is a fact or an assumption (or has keys under it that are).
    for table in ("site", "mirror", "aim", "workspace", "receiver", "cameras"):
        assert any(k == table or k.startswith(table + ".") for k in documented), table


def test_mosaic_matches_public_facts(mosaic):
    assert mosaic.site.latitude_deg == pytest.approx(42.583)
    assert mosaic.site.longitude_deg == pytest.approx(-1.283)
    assert sum(z.modules for z in mosaic.mirror.zones) == 43
    assert len(mosaic.mirror.zones) == 3
    assert 2 * mosaic.mirror.outer_radius_m == pytest.approx(30.0)
    assert len(mosaic.cables) == 8 and len({c.tower for c in mosaic.cables}) == 4
    assert (mosaic.cable.length_min_m, mosaic.cable.length_max_m) == (5.0, 35.0)
    # Towers stand outside the 30 m field.
    assert all(np.hypot(*t.base_m[:2]) > 15.0 for t in mosaic.towers)


def _errors(data):
    with pytest.raises(PlantError) as exc:
        plant_from_dict(data, "test.toml")
    return str(exc.value)


def test_missing_key_is_named(mosaic_dict):
    del mosaic_dict["receiver"]["mass_kg"]
    msg = _errors(mosaic_dict)
    assert "receiver.mass_kg" in msg and "Field required" in msg


def test_wrong_unit_suffix_is_an_unknown_key(mosaic_dict):
    mosaic_dict["receiver"]["mass_lb"] = mosaic_dict["receiver"].pop("mass_kg") * 2.2
    msg = _errors(mosaic_dict)
    assert "receiver.mass_lb" in msg and "unknown key" in msg and "receiver.mass_kg" in msg


def test_pressure_in_hpa_is_caught_with_a_hint(mosaic_dict):
    mosaic_dict["site"]["pressure_pa"] = 964.0
    msg = _errors(mosaic_dict)
    assert "site.pressure_pa = 964.0" in msg and "hPa" in msg


def test_negative_length_is_refused(mosaic_dict):
    mosaic_dict["receiver"]["length_m"] = -4.0
    msg = _errors(mosaic_dict)
    assert "receiver.length_m = -4.0" in msg and "greater than 0" in msg


def test_cable_that_cannot_reach_is_refused(mosaic_dict):
    mosaic_dict["cables"][0]["exit_m"] = [60.0, 60.0, 22.0]
    msg = _errors(mosaic_dict)
    assert "cannot reach" in msg and mosaic_dict["cables"][0]["name"] in msg and "[5.0, 35.0]" in msg


def test_cable_on_an_unknown_tower_is_refused(mosaic_dict):
    mosaic_dict["cables"][0]["tower"] = "middle"
    assert "tower 'middle' is not one of" in _errors(mosaic_dict)


def test_zones_must_tile_and_lie_on_their_sphere(mosaic_dict):
    bad = copy.deepcopy(mosaic_dict)
    bad["mirror"]["zones"][1]["inner_radius_m"] = 7.5
    assert "must meet" in _errors(bad)
    bad = copy.deepcopy(mosaic_dict)
    bad["mirror"]["zones"][2]["sphere_radius_m"] = 14.0
    assert "must be smaller than sphere_radius_m" in _errors(bad)


def test_camera_distortion_count_and_degenerate_pose(mosaic_dict):
    bad = copy.deepcopy(mosaic_dict)
    bad["cameras"][0]["distortion_coefficients"] = [0.1, 0.2, 0.3]
    assert "takes (0, 4, 5, 8) distortion coefficients, got 3" in _errors(bad)
    bad = copy.deepcopy(mosaic_dict)
    bad["cameras"][0]["look_at_m"] = bad["cameras"][0]["position_m"]
    assert "look_at_m equals position_m" in _errors(bad)


def test_documented_keys_must_exist(mosaic_dict):
    mosaic_dict["assumptions"]["receiver.colour"] = "white"
    assert "names the key 'receiver.colour'" in _errors(mosaic_dict)


def test_camera_pose_follows_opencv_axes(mosaic):
    cam = mosaic.cameras[0]
    T = cam.T_C_W
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1)
    # The look-at point is on the optical axis, in front; the world's up appears as -y in the image.
    p = R @ np.array(cam.look_at_m) + T[:3, 3]
    assert p[2] > 0 and np.hypot(p[0], p[1]) < 1e-9
    assert (R @ np.array([0, 0, 1.0]))[1] < 0
    # Its centre is the position.
    np.testing.assert_allclose(-R.T @ T[:3, 3], cam.position_m, atol=1e-12)


def test_load_errors(tmp_path):
    with pytest.raises(PlantError, match="not a file, nor a preset"):
        load_plant(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = ")
    with pytest.raises(PlantError, match="not valid TOML"):
        load_plant(bad)


def test_led_and_target_ids_are_strings(mosaic_dict, lab):
    """The presets' integer ids read as their decimal strings; named ids are kept; duplicates refused."""
    assert [l["id"] for l in mosaic_dict["receiver"]["leds"]][:3] == [0, 1, 2]  # integers in the file
    p = plant_from_dict(copy.deepcopy(mosaic_dict), "test.toml")
    assert p.led_ids.tolist()[:3] == ["0", "1", "2"] and p.led_ids.dtype.kind == "U"
    assert all(isinstance(t.id, str) for t in lab.reference_targets)
    d = copy.deepcopy(mosaic_dict)
    for k, led in enumerate(d["receiver"]["leds"]):
        led["id"] = f"led{k}"
    assert plant_from_dict(d, "test.toml").led_ids.tolist()[:2] == ["led0", "led1"]
    d["receiver"]["leds"][1]["id"] = " led0"
    assert "LED ids must be unique" in _errors(d)
    d["receiver"]["leds"][1]["id"] = ""
    assert "the id is empty" in _errors(d)


def test_tower_structure_and_layered_drum_are_optional(mosaic_dict):
    # absent: rigid towers and an ideal drum
    for t in mosaic_dict["towers"]:
        t.pop("structure", None)
    for k in ("turns_per_layer", "layer_pitch_m", "dead_turns", "torsional_stiffness_n_m_per_rad"):
        mosaic_dict["winch"].pop(k, None)
    for k in [k for k in mosaic_dict["assumptions"] if k.startswith("towers.") or k.startswith("winch.")]:
        del mosaic_dict["assumptions"][k]
    p = plant_from_dict(mosaic_dict)
    assert all(t.structure is None for t in p.towers) and p.winch.turns_per_layer is None


def test_mosaic_documents_its_towers_and_drum(mosaic):
    assert all(t.structure is not None for t in mosaic.towers)
    for key in ("towers.0.structure", "winch.turns_per_layer", "winch.layer_pitch_m",
                "winch.torsional_stiffness_n_m_per_rad"):
        assert key in mosaic.assumptions


def test_layering_needs_both_keys(mosaic_dict):
    del mosaic_dict["winch"]["layer_pitch_m"]
    del mosaic_dict["assumptions"]["winch.layer_pitch_m"]
    assert "turns_per_layer and layer_pitch_m go together" in _errors(mosaic_dict)


def test_tower_stiffness_must_be_positive(mosaic_dict):
    mosaic_dict["towers"][0]["structure"]["bending_stiffness_n_m2"] = -1.0
    assert "towers.0.structure.bending_stiffness_n_m2" in _errors(mosaic_dict)

"""run.toml: the defaults make a whole configuration, the documented example is valid, every kind of
mistake gets an error naming the key, the value and the expectation before anything starts."""

from __future__ import annotations

import datetime as dt
import re

import pytest

from cabletrack.runtime import config as config_module
from cabletrack.runtime.config import (RunConfigError, default_config, load_run_config, resolve,
                                       run_config_from_dict)

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def test_default_twin_config_resolves_against_the_plant(mosaic):
    cfg, plant = resolve(default_config("mosaic-30m", "twin"))
    assert plant.name == "mosaic-30m"
    assert cfg.cameras == [c.name for c in mosaic.cameras] and len(cfg.cameras) == 8
    assert cfg.rates.control_period_s == mosaic.controller.step_s
    assert cfg.speed == 1 and cfg.backend.drives == "twin" and cfg.states.safe_state == "STOW"
    assert cfg.frame_period_s == pytest.approx(0.1)
    assert cfg.tolerance_s == pytest.approx(0.025) and cfg.deadline_s == pytest.approx(0.15)


def test_default_replay_config(tmp_path):
    obs = tmp_path / "obs.jsonl"
    obs.write_text("")
    cfg, _ = resolve(default_config("lab-1to15", "replay", replay_frames=str(obs), speed="max"))
    assert cfg.backend.frames == "replay" and cfg.backend.drives == "none" and cfg.backend.weather == "twin"
    assert cfg.speed == "max"
    with pytest.raises(RunConfigError, match="backend 'hardware'"):
        default_config("lab-1to15", "hardware")


def test_the_documented_example_is_valid(tmp_path):
    """The example in the module docstring is a valid run.toml (with its recordings present)."""
    doc = config_module.__doc__
    text = doc[doc.index('plant = "mosaic-30m"'):doc.index('synchronous = "NORMAL"') + len('synchronous = "NORMAL"')]
    text = re.sub(r"(?m)^    ", "", text)
    (tmp_path / "day.jsonl").write_text("")
    (tmp_path / "wind.csv").write_text("time_utc,speed_m_s\n")
    (tmp_path / "run.toml").write_text(text)
    cfg = load_run_config(tmp_path / "run.toml")
    assert cfg.speed == 60 and cfg.start_utc == T0 and cfg.end_utc == T0 + dt.timedelta(hours=1)
    assert cfg.replay.frames == str(tmp_path / "day.jsonl")  # relative to the file's folder
    assert cfg.telemetry.path == str(tmp_path / "telemetry.sqlite")
    resolve(cfg)


def base(**kw):
    d = {"plant": "mosaic-30m", "start_utc": T0}
    d.update(kw)
    return d


@pytest.mark.parametrize("data, pattern", [
    (base(speed=0), r"speed = 0: expected a number > 0 \(1 is real time\) or 'max'"),
    (base(speed="fast"), r"1 problem.*\n  - speed = 'fast': expected a number > 0"),
    (base(backend={"frames": "camlink"}), r"backend.frames = 'camlink': Input should be 'twin', 'replay' or 'gige'"),
    (base(backend={"drives": "ethercat"}), r"backend.drives = 'ethercat': Input should be 'twin', 'none' or 'canopen'"),
    (base(rates={"frame_rate_hz": -1}), r"rates.frame_rate_hz = -1: Input should be greater than 0"),
    (base(rates={"frame_rate": 10}), r"rates.frame_rate = 10: unknown key"),
    (base(timeouts={"camera_missing_frames": 0}), r"timeouts.camera_missing_frames = 0: .*greater than or equal to 1"),
    (base(telemetry={"batch": 5000}), r"telemetry.batch = 5000: .*less than or equal to 1000"),
    (base(grouping={"by": "time"}), r"grouping.by = 'time'"),
    (base(start_utc=dt.datetime(2026, 6, 21, 12)), r"start_utc = .*must carry its UTC offset"),
    (base(end_utc=T0), r"end_utc .* must be after start_utc"),
    (base(cameras=["ne", "ne"]), r"cameras = \['ne', 'ne'\]: .*unique"),
    (base(backend={"frames": "replay", "drives": "none"}), r"needs replay.frames"),
    (base(backend={"weather": "replay"}), r"needs replay.weather"),
    (base(backend={"frames": "replay"}, replay={"frames": "x.jsonl"}), r"drives = 'none' to measure a recording"),
    ({"speed": 1}, r"plant: Field required"),
])
def test_schema_errors_name_the_key_value_and_expectation(data, pattern):
    with pytest.raises(RunConfigError, match=pattern) as err:
        run_config_from_dict(data, "run.toml")
    assert str(err.value).startswith("run.toml: ")


@pytest.mark.parametrize("data, pattern", [
    (base(cameras=["ne", "e-low", "nw"]), r"cameras = .*unknown camera\(s\) \['ne', 'nw'\]; the plant 'mosaic-30m' has \['e-low'"),
    (base(plant="no-such-plant"), r"plant = 'no-such-plant': no plant"),
    (base(plant="lab-1to15"), r"the plant 'lab-1to15' has no cable robot; use drives = 'none'"),
    (base(backend={"frames": "replay", "drives": "none"}, replay={"frames": "/nonexistent/x.jsonl"}),
     r"replay.frames = '/nonexistent/x.jsonl': no such file"),
])
def test_errors_against_the_plant_before_anything_starts(data, pattern):
    cfg = run_config_from_dict(data, "run.toml")
    with pytest.raises(RunConfigError, match=pattern):
        resolve(cfg)


def test_file_errors(tmp_path):
    with pytest.raises(RunConfigError, match="no run configuration"):
        load_run_config(tmp_path / "absent.toml")
    (tmp_path / "bad.toml").write_text("plant = \n")
    with pytest.raises(RunConfigError, match="not valid TOML"):
        load_run_config(tmp_path / "bad.toml")

"""`cabletrack pose ...` in-process: simulate -> solve round trip, clear errors, accuracy table."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app
from cabletrack.geometry.transforms import rvec_from_R

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()


def test_simulate_then_solve_recovers_the_true_pose(tmp_path):
    obs, truth = tmp_path / "obs.json", tmp_path / "truth.jsonl"
    r = runner.invoke(app, ["pose", "simulate", "--plant", "mosaic-30m", "--time", "2026-06-21T12:00:00+02:00",
                            "--spurious", "1", "--seed", "3", "-o", str(obs), "--truth", str(truth)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["pose", "solve", "--plant", "mosaic-30m", "--observations", str(obs), "--sigma-px", "0.2", "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    true = json.loads(truth.read_text().splitlines()[0])
    assert res["valid"] and res["cameras_used"] >= 6
    sig = np.sqrt(np.diag(res["covariance"])[3:])
    assert np.all(np.abs(np.subtract(res["position_m"], true["position_m"])) < 5 * sig)
    axis_est, axis_true = np.array(res["rotation_matrix"])[:, 2], np.array(true["rotation_matrix"])[:, 2]
    assert np.arccos(np.clip(axis_est @ axis_true, -1, 1)) < 0.003


def test_jsonl_gives_one_result_per_line_and_tracks(tmp_path):
    obs = tmp_path / "day.jsonl"
    r = runner.invoke(app, ["pose", "simulate", "--plant", "mosaic-30m", "--date", "2026-03-20", "--step", "1min",
                            "-o", str(obs)])
    assert r.exit_code == 0, r.output
    lines = obs.read_text().splitlines()[:6]
    obs.write_text("\n".join(lines) + "\n")
    r = runner.invoke(app, ["pose", "solve", "--plant", "mosaic-30m", "--observations", str(obs), "--sigma-px", "0.2", "--json"])
    assert r.exit_code == 0, r.output
    rows = [json.loads(x) for x in r.stdout.splitlines()]
    assert len(rows) == 6 and all(x["valid"] for x in rows)
    assert rows[0]["mode"] == "cold start" and all(x["mode"] == "tracking" for x in rows[1:])


def test_bad_input_gives_a_clear_error(tmp_path):
    obs = tmp_path / "obs.json"
    obs.write_text(json.dumps({"time": None, "cameras": {"nobody": [[1, 2]]}}))
    r = runner.invoke(app, ["pose", "solve", "--plant", "mosaic-30m", "--observations", str(obs)])
    assert r.exit_code != 0 and "nobody" in r.stderr and "Traceback" not in r.output
    obs.write_text("not json at all")
    r = runner.invoke(app, ["pose", "solve", "--plant", "mosaic-30m", "--observations", str(obs)])
    assert r.exit_code != 0 and "not JSON" in r.stderr
    obs.write_text(json.dumps({"time": None, "cameras": {"e-low": []}}))
    r = runner.invoke(app, ["pose", "solve", "--plant", "mosaic-30m", "--observations", str(obs), "--json"])
    assert r.exit_code == 0 and json.loads(r.stdout)["valid"] is False
    assert "too few LEDs" in json.loads(r.stdout)["reason"]
    r = runner.invoke(app, ["pose", "solve", "--observations", str(obs)])
    assert r.exit_code != 0 and "--plant" in r.stderr


def test_accuracy_table_and_plot(tmp_path):
    png = tmp_path / "acc.png"
    r = runner.invoke(app, ["pose", "accuracy", "--plant", "mosaic-30m", "--step", "61h", "--grid", "2",
                            "--reachable-grid", "5", "--plot", str(png), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["year"]["valid"] == out["year"]["poses"] > 0
    assert 0 < out["volume"]["poses"] < 125 and out["settings"]["reachable_grid"] == 5
    assert out["year"]["position_error_m"]["p95"] < 0.005
    assert png.stat().st_size > 10_000
    r = runner.invoke(app, ["pose", "accuracy", "--plant", "mosaic-30m", "--reachable-grid", "1"])
    assert r.exit_code != 0 and "--reachable-grid" in r.stderr


def test_solve_from_camera_file_and_targets_with_a_prior(tmp_path):
    """--cameras network.yaml --targets leds.csv (no emission cones known) and --prior pose.json."""
    from cabletrack.camera import cameras_from_plant, write_camera_file
    from cabletrack.plant import load_plant
    from cabletrack.exchange.targets import write_targets

    plant = load_plant("mosaic-30m")
    net, leds, obs, truth = (tmp_path / n for n in ("network.yaml", "leds.csv", "obs.json", "truth.jsonl"))
    write_camera_file(net, cameras_from_plant(plant))
    write_targets(leds, plant.led_ids, plant.led_positions_m)
    r = runner.invoke(app, ["pose", "simulate", "--plant", "mosaic-30m", "--time", "2026-09-01T15:00:00+02:00",
                            "--seed", "5", "-o", str(obs), "--truth", str(truth)])
    assert r.exit_code == 0, r.output
    true = json.loads(truth.read_text().splitlines()[0])
    prior = tmp_path / "prior.json"
    p = dict(true)
    p["position_m"] = (np.array(true["position_m"]) + [0.03, -0.02, 0.04]).tolist()
    prior.write_text(json.dumps(p))
    r = runner.invoke(app, ["pose", "solve", "--cameras", str(net), "--targets", str(leds), "--observations", str(obs),
                            "--prior", str(prior), "--sigma-px", "0.2", "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert res["valid"] and res["mode"] == "tracking"
    sig = np.sqrt(np.diag(res["covariance"])[3:])
    assert np.all(np.abs(np.subtract(res["position_m"], true["position_m"])) < 5 * sig)
    # a camera file that does not exist is a clear error
    r = runner.invoke(app, ["pose", "solve", "--cameras", str(tmp_path / "none.yaml"), "--targets", str(leds),
                            "--observations", str(obs)])
    assert r.exit_code != 0 and "Traceback" not in r.output


@pytest.mark.slow
def test_from_images_through_the_renderer_and_detector(tmp_path):
    """Image mode: frames rendered by cabletrack.sim, LEDs found by cabletrack.vision, pose solved."""
    import cv2

    from cabletrack.camera import cameras_from_plant
    from cabletrack.optics import year_trajectory
    from cabletrack.plant import load_plant
    from cabletrack.sim.render import render_view

    plant = load_plant("mosaic-30m")
    _, a = year_trajectory(plant, step="1h")
    i = 1500
    paths = []
    for cam in cameras_from_plant(plant)[::2]:  # the four low cameras
        frame = render_view(plant, cam, a.T_W_R[i], a.sun_vector[i], seed=1)
        paths.append(tmp_path / f"{cam.name}.png")
        cv2.imwrite(str(paths[-1]), frame.image)
    r = runner.invoke(app, ["pose", "from-images", "--plant", "mosaic-30m", *map(str, paths), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert res["valid"], res
    sig = np.sqrt(np.diag(res["covariance"])[3:])
    assert np.all(np.abs(np.subtract(res["position_m"], a.T_W_R[i][:3, 3])) < 5 * sig + 1e-4)
    r = runner.invoke(app, ["pose", "from-images", "--plant", "mosaic-30m", str(tmp_path / "nobody.png")])
    assert r.exit_code != 0 and "camera name" in r.stderr

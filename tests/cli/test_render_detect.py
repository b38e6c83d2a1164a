"""`cabletrack render`, `render coverage` and `detect`, run in-process: the files they write, the
truth they report against the library, and their errors."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()
TIME = "2026-02-21T10:00:00Z"
SUN_TIME = "2026-12-21T11:40:00Z"  # n-low (facing south) has the sun and 4 glints in view: docs/images/detections.png


def test_render_then_detect_finds_the_truth(tmp_path):
    view = tmp_path / "view.png"
    r = runner.invoke(app, ["render", "--plant", "mosaic-30m", "--camera", "n-low", "--time", SUN_TIME, "-o",
                            str(view), "--json"])
    assert r.exit_code == 0, r.stderr
    out = json.loads(r.stdout)
    leds = out["cameras"]["n-low"]["leds"]
    assert out["cameras"]["n-low"]["sun_uv"] is not None  # the sun is in this view
    truth = json.loads(view.with_suffix(".truth.json").read_text())
    assert truth["cameras"]["n-low"]["leds"] == leds
    r = runner.invoke(app, ["detect", str(view), "--json"])
    assert r.exit_code == 0, r.stderr
    blobs = json.loads(r.stdout)[0]["blobs"]
    well = np.array([l["uv"] for l in leds if l["well_exposed"]])
    xy = np.array([[b["x"], b["y"]] for b in blobs])
    assert len(well) >= 2
    d = np.hypot(xy[:, None, 0] - well[None, :, 0], xy[:, None, 1] - well[None, :, 1]).min(axis=0)
    assert np.all(d < 0.1)
    fig = tmp_path / "fig.png"
    r = runner.invoke(app, ["detect", str(view), "--truth", str(view.with_suffix(".truth.json")), "--draw", str(fig)])
    assert r.exit_code == 0, r.stderr
    assert fig.stat().st_size > 10_000


def test_render_all_and_coverage(tmp_path):
    sheet = tmp_path / "sheet.png"
    frames = tmp_path / "frames"
    r = runner.invoke(app, ["render", "--plant", "mosaic-30m", "--all", "--time", TIME, "-o", str(sheet),
                            "--frames", str(frames)])
    assert r.exit_code == 0, r.stderr
    truth = json.loads(sheet.with_suffix(".truth.json").read_text())
    assert len(truth["cameras"]) == 8
    # One frame per camera, detected into the observations file of DESIGN.md.
    obs = tmp_path / "obs.json"
    pngs = sorted(frames.glob("*.png"))
    assert len(pngs) == 8
    r = runner.invoke(app, ["detect", *map(str, pngs), "--obs", str(obs), "--time", TIME])
    assert r.exit_code == 0, r.stderr
    doc = json.loads(obs.read_text())
    assert doc["time"] == "2026-02-21T10:00:00+00:00" and set(doc["cameras"]) == set(truth["cameras"])
    for name, blobs in doc["cameras"].items():
        vis = np.array([l["uv"] for l in truth["cameras"][name]["leds"] if l["visible"]]).reshape(-1, 2)
        for x, y, sigma in blobs:
            assert np.min(np.hypot(vis[:, 0] - x, vis[:, 1] - y)) < 1.5 and 0 < sigma < 0.5
    png = tmp_path / "cov.png"
    r = runner.invoke(app, ["render", "coverage", "--plant", "mosaic-30m", "--date", "2026-02-21", "--step", "2h",
                            "-o", str(png), "--json"])
    assert r.exit_code == 0, r.stderr
    cov = json.loads(r.stdout)
    frac = np.array(cov["fraction_seen"])
    assert frac.shape == (8, 32) and np.all((frac >= 0) & (frac <= 1))  # 8 cameras, the preset's 32 LEDs
    assert png.stat().st_size > 5_000
    # Independent check of one entry: count the times n-low sees LED 3 with the library directly.
    from cabletrack.camera import camera_from_plant
    from cabletrack.optics import day_trajectory
    from cabletrack.plant import load_plant
    from cabletrack.sim.render import SceneModel, SensorModel, expected_peak_snr, led_flux_e, led_visibility

    p = load_plant("mosaic-30m")
    times, a = day_trajectory(p, "2026-02-21", "2h")
    cam = camera_from_plant(p.camera("n-low"))
    seen = 0
    for T in a.T_W_R:
        v = led_visibility(p, cam, T)
        snr = expected_peak_snr(SensorModel(), led_flux_e(p, SensorModel(), SceneModel(), 0.006, v["distance_m"],
                                                           np.cos(v["emission_angle_rad"])))
        seen += v["hidden_by"][3] == "" and snr[3] >= 20
    assert frac[2, 3] == pytest.approx(seen / len(times))


@pytest.mark.parametrize("args, message", [
    (["render", "--plant", "mosaic-30m", "--camera", "zz", "--time", TIME, "-o", "x.png"], "unknown camera"),
    (["render", "--plant", "mosaic-30m", "--camera", "n-low", "--time", "2026-02-21T10:00"], "offset"),
    (["render", "--plant", "mosaic-30m", "--camera", "n-low", "--time", TIME, "--pose-deg", "1,2"], "3 or 6"),
    (["render", "--plant", "mosaic-30m", "--camera", "n-low", "--time", TIME, "--bits", "9"], "--bits"),
    (["render", "--plant", "nope", "--camera", "n-low", "--time", TIME], "nope"),
])
def test_render_errors(args, message):
    r = runner.invoke(app, args)
    assert r.exit_code != 0 and message in r.stderr
    assert r.exception is None or isinstance(r.exception, SystemExit)


def test_detect_errors(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    r = runner.invoke(app, ["detect", str(bad)])
    assert r.exit_code != 0 and "cannot decode" in r.stderr
    r = runner.invoke(app, ["detect", str(tmp_path / "missing.png")])
    assert r.exit_code != 0 and "no image file" in r.stderr


def test_render_with_a_given_pose():
    r = runner.invoke(app, ["render", "--plant", "mosaic-30m", "--camera", "s-high", "--time", TIME,
                            "--pose-deg", "1,2,9,0,90,0", "--json"])
    assert r.exit_code == 0, r.stderr
    T = np.array(json.loads(r.stdout)["T_W_R"])
    np.testing.assert_allclose(T[:3, 3], [1, 2, 9])
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # +z_R turned 90 deg about y: along +x


def test_render_scan_and_accuracy(tmp_path):
    r = runner.invoke(app, ["render", "scan", "--plant", "mosaic-30m", "--date", "2026-02-21", "--start", "11:00",
                            "--end", "11:00", "--camera", "n-low", "--json"])
    assert r.exit_code == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["frames"] == 1 and out["missed"] == 0 and out["false_blobs"] == 0
    assert out["well_exposed"] == 0 or out["rms_px_per_axis"] < 0.05
    png = tmp_path / "acc.png"
    r = runner.invoke(app, ["render", "accuracy", "--plant", "mosaic-30m", "--camera", "n-high", "--time",
                            "2026-02-21T09:00:00Z", "--seeds", "1", "-o", str(png), "--json"])
    assert r.exit_code == 0, r.stderr
    bins = json.loads(r.stdout)["bins"]
    assert sum(b["n"] for b in bins) > 10 and png.stat().st_size > 5_000
    hi = [b for b in bins if b["snr_lo"] >= 20 and b["n"] >= 3]
    assert hi and all(b["found_fraction"] == 1.0 and b["rms_error_px"] < 0.05 for b in hi)

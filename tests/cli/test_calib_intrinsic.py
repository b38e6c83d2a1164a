"""`cabletrack calib intrinsic` and `cabletrack calib stability` end to end."""

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cabletrack.calibration.board import Board
from cabletrack.camera import CameraModel, camera_from_plant, read_camera_file, write_camera_file
from cabletrack.cli.main import app
from cabletrack.sim.calibration_images import render_calibration_set

runner = CliRunner()
TRUE = CameraModel("t", "pinhole", 640, 480, [[520, 0, 322.3], [0, 518, 241.7], [0, 0, 1]],
                   [-0.28, 0.09, 0.0008, -0.0005, -0.012])
ARGS = ["--pattern", "chessboard", "--cols", "9", "--rows", "6", "--spacing-m", "0.03", "--model", "pinhole"]


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    paths = []
    for i, v in enumerate(render_calibration_set(TRUE, Board("chessboard", 9, 6, 0.03), 6, seed=21)):
        p = d / f"img{i}.png"
        cv2.imwrite(str(p), v.image)
        paths.append(p)
    blank = d / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    return paths, blank


def test_intrinsic_json_and_file(images, tmp_path):
    paths, blank = images
    out = tmp_path / "cam.yaml"
    r = runner.invoke(app, ["calib", "intrinsic", *map(str, paths), str(blank), *ARGS, "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    for key in ("rms_px", "views_used", "views_rejected", "camera_matrix", "distortion_coefficients"):
        assert key in data
    assert len(data["views_used"]) == 6 and data["views_rejected"][0]["view"] == str(blank)
    assert "not found" in data["views_rejected"][0]["reason"]
    assert data["rms_px"] < 0.1
    K = np.array(data["camera_matrix"])
    assert abs(K[0, 0] - 520) < 3 * data["std"]["fx"] + 1e-9
    # the file: read by cv2.FileStorage and cabletrack, with the same numbers, and its record
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert np.array_equal(fs.getNode("camera_matrix").mat(), K)
    prov = fs.getNode("provenance")
    assert prov.getNode("settings").getNode("pattern").string() == "chessboard"
    assert prov.getNode("versions").getNode("opencv").string() == cv2.__version__
    assert prov.getNode("inputs").size() == 7 and len(prov.getNode("inputs").at(0).getNode("sha256").string()) == 64
    fs.release()
    (cam,) = read_camera_file(out)
    assert cam.info["rms_px"] == pytest.approx(data["rms_px"], rel=1e-12)
    assert (tmp_path / "cam.coverage.png").is_file() and (tmp_path / "cam.residuals.png").is_file()


def test_failed_calibration_keeps_the_existing_file(images, tmp_path):
    paths, blank = images
    out = tmp_path / "cam.yaml"
    write_camera_file(out, TRUE)
    before = out.read_bytes()
    r = runner.invoke(app, ["calib", "intrinsic", str(paths[0]), str(paths[1]), str(blank), *ARGS, "-o", str(out)])
    assert r.exit_code != 0
    assert "too few good views: 2" in r.output and "left untouched" in r.output
    assert out.read_bytes() == before
    r = runner.invoke(app, ["calib", "intrinsic", str(paths[0]), *ARGS[:-1], "kb", "-o", str(out)])
    assert r.exit_code != 0 and "--model 'kb'" in r.output
    r = runner.invoke(app, ["calib", "intrinsic", str(paths[0]), "--pattern", "hexagons", *ARGS[2:], "-o", str(out)])
    assert r.exit_code != 0 and "unknown pattern 'hexagons'" in r.output
    assert out.read_bytes() == before


def test_stability_cli(mosaic, tmp_path):
    pc = mosaic.cameras[0]
    ref = camera_from_plant(pc).replace(T_C_W=None)
    write_camera_file(tmp_path / "ref.yaml", ref)
    K = ref.K.copy()
    K[0, 2] += 0.2  # a 0.2 px principal point shift in x: every point moves 0.2 px in x, 0 in y
    write_camera_file(tmp_path / "s1.yaml", ref.replace(K=K))
    write_camera_file(tmp_path / "s0.yaml", ref)
    (tmp_path / "sessions.csv").write_text("path,time,housing_temperature_c\ns0.yaml,2026-06-01T12:00:00Z,25\n"
                                           "s1.yaml,2026-07-15T13:00:00Z,56\n")
    r = runner.invoke(app, ["calib", "stability", "--reference", str(tmp_path / "ref.yaml"), "--sessions",
                            str(tmp_path / "sessions.csv"), "--plant", "mosaic-30m", "--camera", pc.name,
                            "--step", "3h", "--plot", str(tmp_path / "st.png"), "--json"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)["sessions"]
    assert rows[0]["max_dx_px"] == 0 and rows[0]["max_dy_px"] == 0
    assert rows[1]["max_dx_px"] == pytest.approx(0.2, abs=1e-9) and rows[1]["rms_dx_px"] == pytest.approx(0.2, abs=1e-9)
    assert rows[1]["max_dy_px"] < 1e-9 and rows[1]["housing_temperature_c"] == 56
    assert (tmp_path / "st.png").is_file()
    r = runner.invoke(app, ["calib", "stability", "--reference", str(tmp_path / "ref.yaml"), "--sessions",
                            str(tmp_path / "sessions.csv"), "--plant", "mosaic-30m", "--camera", "nope"])
    assert r.exit_code != 0 and "unknown camera 'nope'" in r.output


def test_duplicates_and_missing_images_are_refused(images, tmp_path):
    paths, _ = images
    out = tmp_path / "cam.yaml"
    (tmp_path / "more").mkdir()
    copy = tmp_path / "more" / "copy.png"
    copy.write_bytes(paths[0].read_bytes())  # the same photograph under another name
    for given, word in [([paths[0]] * 4 + paths[1:3], "more than once"), ([*paths[:4], copy], "more than once"),
                        ([*paths[:4], tmp_path / "more" / "nope.png"], "do not exist")]:
        r = runner.invoke(app, ["calib", "intrinsic", *map(str, given), *ARGS, "-o", str(out)])
        assert r.exit_code == 2 and word in " ".join(r.output.split()), r.output
        assert not out.exists()


def test_output_into_the_image_folder_is_refused(images):
    paths, _ = images
    out = paths[0].parent / "cam.yaml"
    r = runner.invoke(app, ["calib", "intrinsic", *map(str, paths), *ARGS, "-o", str(out)])
    assert r.exit_code == 2 and "inside the input folder" in " ".join(r.output.split()), r.output
    assert not out.exists() and not list(paths[0].parent.glob("*.coverage.png"))


def test_a_worse_result_keeps_the_better_file(images, tmp_path):
    paths, _ = images
    out = tmp_path / "cam.yaml"
    assert runner.invoke(app, ["calib", "intrinsic", *map(str, paths), *ARGS, "-o", str(out)]).exit_code == 0
    good = out.read_bytes()
    r = runner.invoke(app, ["calib", "intrinsic", *map(str, paths[:4]), *ARGS, "-o", str(out), "--json"])
    assert r.exit_code == 1, r.output
    err = json.loads(r.stdout)["error"]
    assert err["key"] == "--output" and "used 6 views, the new result 4" in err["message"]
    assert out.read_bytes() == good
    # the same views again are not worse: replaced; --force replaces a worse one, with a warning
    assert runner.invoke(app, ["calib", "intrinsic", *map(str, paths), *ARGS, "-o", str(out)]).exit_code == 0
    r = runner.invoke(app, ["calib", "intrinsic", *map(str, paths[:4]), *ARGS, "-o", str(out), "--force", "--json"])
    assert r.exit_code == 0 and "replaced although" in json.loads(r.stdout)["warnings"][0]
    assert len(read_camera_file(out)[0].info["views_used"]) == 4

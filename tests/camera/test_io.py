"""Camera files: written by cabletrack, read back by cv2.FileStorage and by cabletrack with the same numbers."""

import math

import cv2
import numpy as np
import pytest

from cabletrack.camera import CameraModel, read_camera_file, write_camera_file
from cabletrack.camera.io import CameraFileError
from cabletrack.geometry import T_from_rvec_tvec, rvec_tvec_from_T

rng = np.random.default_rng(5)
K = np.array([[812.123456789012, 0.0, 320.987654321], [0.0, 809.5555555555, 241.1234567891], [0, 0, 1.0]])
T = T_from_rvec_tvec(rng.normal(size=3) * 0.3, rng.normal(size=3))


def _cams():
    return [CameraModel("p", "pinhole", 640, 480, K, rng.normal(size=8) * 0.01, T),
            CameraModel("f", "fisheye", 1280, 1024, K, rng.normal(size=4) * 0.01, theta_max=math.radians(75)),
            CameraModel("o", "omnidir", 1280, 1024, K, [-0.1, 0.01, 0.001], T)]


def test_single_camera_read_by_cv2_filestorage(tmp_path):
    cam = _cams()[0]
    path = write_camera_file(tmp_path / "cam.yaml", cam, extra={"rms_px": 0.31, "per_view_rms_px": [0.3, 0.32],
                                                                 "settings": {"pattern": "chessboard", "cols": 9}})
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.getNode("model").string() == "pinhole"
    assert int(fs.getNode("image_width").real()) == 640
    assert np.array_equal(fs.getNode("camera_matrix").mat(), K)
    assert np.array_equal(fs.getNode("distortion_coefficients").mat().ravel(), cam.dist)
    rvec, tvec = rvec_tvec_from_T(T)
    assert np.allclose(fs.getNode("rvec").mat().ravel(), rvec, atol=1e-15)
    assert np.array_equal(fs.getNode("tvec").mat().ravel(), tvec)
    assert fs.getNode("rms_px").real() == 0.31
    assert fs.getNode("settings").getNode("pattern").string() == "chessboard"
    fs.release()
    (back,) = read_camera_file(path)
    assert back.name == "p" and back.model == "pinhole" and back.pose_known
    assert np.array_equal(back.K, K) and np.array_equal(back.dist, cam.dist)
    assert np.allclose(back.T_C_W, T, atol=1e-14)
    assert back.info["rms_px"] == 0.31 and back.info["settings"]["cols"] == 9
    assert np.allclose(back.info["per_view_rms_px"], [[0.3, 0.32]])


def test_network_round_trip(tmp_path):
    cams = _cams()
    path = write_camera_file(tmp_path / "net.yaml", cams, extra={"inputs": ["a.png", "b.png"]})
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    seq = fs.getNode("cameras")
    assert seq.isSeq() and seq.size() == 3
    assert seq.at(2).getNode("model").string() == "omnidir"
    fs.release()
    back = read_camera_file(path)
    for a, b in zip(cams, back):
        assert (a.name, a.model, a.width, a.height, a.pose_known) == (b.name, b.model, b.width, b.height, b.pose_known)
        assert np.array_equal(a.K, b.K) and np.array_equal(a.dist, b.dist)
        assert a.theta_max == pytest.approx(b.theta_max, abs=1e-15)
        p = rng.normal(size=(50, 3)) + [0, 0, 5]
        assert np.allclose(a.project(p)[0], b.project(p)[0], atol=1e-9, equal_nan=True)


def test_bad_files_are_named(tmp_path):
    with pytest.raises(CameraFileError, match="does not exist"):
        read_camera_file(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\n---\nname: x\nmodel: pinhole\n")
    with pytest.raises(CameraFileError, match="missing keys"):
        read_camera_file(bad)
    with pytest.raises(ValueError, match=".yaml"):
        write_camera_file(tmp_path / "cam.txt", _cams()[0])


def test_failed_write_keeps_the_old_file(tmp_path):
    path = write_camera_file(tmp_path / "cam.yaml", _cams()[0])
    before = path.read_text()
    with pytest.raises(ValueError):
        write_camera_file(path, [])
    assert path.read_text() == before


@pytest.mark.parametrize("cut", [0, 40, 120, 300, 600])
def test_empty_or_truncated_files_are_camera_file_errors(tmp_path, cut):
    good = write_camera_file(tmp_path / "good.yaml", _cams()).read_text()
    assert len(good) > 600
    bad = tmp_path / "cut.yaml"
    bad.write_text(good[:cut])
    with pytest.raises(CameraFileError, match="cut.yaml"):
        read_camera_file(bad)


def test_camera_file_frame(tmp_path):
    from cabletrack.camera.io import camera_file_frame

    assert camera_file_frame(write_camera_file(tmp_path / "w.yaml", _cams(), extra={"frame": "world"})) == "world"
    assert camera_file_frame(write_camera_file(tmp_path / "n.yaml", _cams())) is None
    assert camera_file_frame(tmp_path / "missing.yaml") is None

"""The camera file: OpenCV FileStorage YAML, read and written with ``cv2.FileStorage`` (DESIGN.md).

One camera is a map at the top level::

    name, model ('pinhole' | 'fisheye' | 'omnidir'), image_width, image_height,
    camera_matrix (3x3), distortion_coefficients (1xN, the model's own order),
    rvec, tvec (3x1, T_C_W, world to camera, as solvePnP) where the pose is known,
    theta_max_deg where a field limit was set by the user,
    plus any extra keys (calibration results: rms_px, per_view_rms_px, std devs, inputs, settings).

A camera network file holds a sequence ``cameras`` of such maps (extra keys at the top level).
For ``omnidir`` (Scaramuzza / MATLAB fisheye) the camera matrix is the local pinhole
``[[a0 c, a0 d, cx], [a0 e, a0, cy], [0, 0, 1]]`` (the affine terms c, d, e and the distortion
centre) and the coefficients are the normalised polynomial (b2, b3, b4, ...), b_k = a_k a0^(k-1);
the file's comment says so.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable

import cv2
import numpy as np

from cabletrack.exchange.atomic import atomic_path
from cabletrack.geometry import T_from_rvec_tvec, rvec_tvec_from_T

from .models import CameraModel

_CAMERA_KEYS = {"name", "model", "image_width", "image_height", "camera_matrix", "distortion_coefficients",
                "rvec", "tvec", "theta_max_deg"}

_COMMENTS = {
    "pinhole": "pinhole: OpenCV distortion order k1 k2 p1 p2 [k3 [k4 k5 k6]]",
    "fisheye": "fisheye: OpenCV Kannala-Brandt, theta_d = theta (1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8)",
    "omnidir": ("omnidir: Scaramuzza polynomial (MATLAB fisheyeIntrinsics). camera_matrix = [[a0 c, a0 d, cx], "
                "[a0 e, a0, cy], [0, 0, 1]] (stretch [c d; e 1], distortion centre 0-based); "
                "distortion_coefficients = b2 b3 b4 ... with b_k = a_k a0^(k-1): "
                "ray = (x_n, y_n, 1 + b2 rho^2 + b3 rho^3 + ...)"),
}


class CameraFileError(ValueError):
    """A camera file that cannot be read or does not describe cameras."""


def write_camera_file(path, cameras, extra: dict[str, Any] | None = None) -> Path:
    """Write one camera (a CameraModel) or a network (a sequence of them) to ``path`` (.yaml/.yml).

    ``extra`` keys are written at the top level (numbers, strings, arrays, lists, nested dicts);
    a camera's own ``info`` dict is written inside its map. The file is written to a temporary
    name and then renamed, so a failure never leaves a half-written file over a good one.
    """
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(f"camera file must end in .yaml or .yml, got {str(path)!r}")
    single = isinstance(cameras, CameraModel)
    cams = [cameras] if single else list(cameras)
    if not cams or not all(isinstance(c, CameraModel) for c in cams):
        raise ValueError("cameras must be a CameraModel or a non-empty sequence of CameraModel")
    extra = dict(extra or {})
    clash = set(extra) & (_CAMERA_KEYS | {"cameras"})
    if clash:
        raise ValueError(f"extra keys {sorted(clash)} would overwrite camera keys")
    with atomic_path(path) as tmp:
        _write_file(tmp, path, cams, single, extra)
    return path


def _write_file(tmp: Path, path: Path, cams, single: bool, extra: dict) -> None:
    fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise OSError(f"cannot write camera file {str(path)!r}")
    try:
        fs.writeComment("cabletrack camera file (OpenCV FileStorage). Units: px, m, rad; T_C_W world to camera.")
        for model in sorted({c.model for c in cams}):
            fs.writeComment(_COMMENTS[model])
        if single:
            _write_camera(fs, cams[0], inside_seq=False)
        else:
            fs.startWriteStruct("cameras", cv2.FileNode_SEQ)
            for c in cams:
                fs.startWriteStruct("", cv2.FileNode_MAP)
                _write_camera(fs, c, inside_seq=True)
                fs.endWriteStruct()
            fs.endWriteStruct()
        for k, v in extra.items():
            _write_value(fs, k, v)
    finally:
        fs.release()


def _write_camera(fs, cam: CameraModel, inside_seq: bool) -> None:
    fs.write("name", cam.name)
    fs.write("model", cam.model)
    fs.write("image_width", int(cam.width))
    fs.write("image_height", int(cam.height))
    fs.write("camera_matrix", np.asarray(cam.K, dtype=np.float64))
    d = np.asarray(cam.dist, dtype=np.float64)
    if d.size == 0:  # FileStorage cannot hold an empty matrix: zeros mean the same model
        d = np.zeros(5 if cam.model == "pinhole" else 3)
    fs.write("distortion_coefficients", d.reshape(1, -1))
    if cam.pose_known:
        rvec, tvec = rvec_tvec_from_T(cam.T_C_W)
        fs.write("rvec", rvec.reshape(3, 1))
        fs.write("tvec", tvec.reshape(3, 1))
    if cam._theta_max_user is not None:
        fs.write("theta_max_deg", math.degrees(cam._theta_max_user))
    for k, v in cam.info.items():
        if k in _CAMERA_KEYS:
            continue
        _write_value(fs, k, v)


def _write_value(fs, key: str, v: Any) -> None:
    if v is None:
        return
    if isinstance(v, (bool, np.bool_)):
        fs.write(key, int(v))
    elif isinstance(v, (int, np.integer)):
        fs.write(key, int(v))
    elif isinstance(v, (float, np.floating)):
        fs.write(key, float(v))
    elif isinstance(v, str):
        fs.write(key, v)
    elif isinstance(v, Path):
        fs.write(key, str(v))
    elif isinstance(v, dict):
        fs.startWriteStruct(key, cv2.FileNode_MAP)
        for k2, v2 in v.items():
            _write_value(fs, str(k2), v2)
        fs.endWriteStruct()
    elif isinstance(v, np.ndarray) and v.dtype.kind in "fiub" and v.size > 0 and v.ndim <= 2:
        a = v.astype(np.float64)
        fs.write(key, a.reshape(1, -1) if a.ndim < 2 else a)
    elif isinstance(v, (list, tuple, np.ndarray)):
        items = list(v)
        if items and all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
                         for x in items):
            fs.write(key, np.asarray(items, dtype=np.float64).reshape(1, -1))
            return
        fs.startWriteStruct(key, cv2.FileNode_SEQ)
        for x in items:
            _write_value(fs, "", x)
        fs.endWriteStruct()
    else:
        fs.write(key, str(v))


def _node_value(node) -> Any:
    if node.isMap():
        keys = node.keys()
        if set(keys) >= {"rows", "cols", "dt", "data"}:
            m = node.mat()
            return np.asarray(m, dtype=float) if m is not None else np.zeros((0, 0))
        return {k: _node_value(node.getNode(k)) for k in keys}
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    return None


def read_camera_file(path) -> list[CameraModel]:
    """Read one camera or a network from an OpenCV FileStorage YAML file.

    Returns a list of CameraModel (one element for a single-camera file). Keys other than the
    camera's own go into ``cam.info`` (for a single camera, the top-level extra keys too).
    Raises CameraFileError naming the file and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise CameraFileError(f"camera file {str(path)!r} does not exist")
    if path.stat().st_size == 0:
        raise CameraFileError(f"camera file {str(path)!r} is empty; expected OpenCV FileStorage YAML")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:  # OpenCV's parser raises SystemError on truncated YAML
        reason = str(err).splitlines()[-1].strip() if isinstance(err, cv2.error) else "truncated or malformed YAML"
        raise CameraFileError(f"camera file {str(path)!r} is not OpenCV FileStorage YAML ({reason})") from None
    if not fs.isOpened():
        raise CameraFileError(f"camera file {str(path)!r} cannot be opened by cv2.FileStorage")
    try:
        root = _node_value(fs.root())
    finally:
        fs.release()
    if not isinstance(root, dict):
        raise CameraFileError(f"camera file {str(path)!r} holds no map at the top level")
    try:
        if "cameras" in root:
            seq = root["cameras"]
            if not isinstance(seq, list) or not seq:
                raise CameraFileError(f"camera file {str(path)!r}: 'cameras' must be a non-empty sequence of maps")
            return [_camera_from_dict(d, path, i) for i, d in enumerate(seq)]
        return [_camera_from_dict(root, path, None)]
    except CameraFileError:
        raise
    except (ValueError, TypeError, KeyError, IndexError) as err:  # a matrix or number that is not one
        raise CameraFileError(f"camera file {str(path)!r}: a value cannot be read ({err}); truncated or "
                              "malformed YAML? expected OpenCV FileStorage YAML as written by cabletrack") from None


def camera_file_frame(path) -> str | None:
    """The top-level 'frame' of a camera network file as `calib extrinsic` writes it ('world': W in metres;
    'network': a reference camera's frame, first baseline = 1), or None when the file has none."""
    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return None
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):
        return None
    try:
        node = fs.getNode("frame")
        return node.string() if not node.empty() and node.isString() else None
    finally:
        fs.release()


def read_camera_network(path) -> list[CameraModel]:
    """A camera network to measure poses in the world frame W: a camera file (``calib extrinsic``'s
    output) whose every camera has its pose (rvec, tvec) and whose frame is not the network frame
    (first baseline = 1, not metres: a pose there is not in W). Raises CameraFileError naming the
    file and what was expected."""
    cams = read_camera_file(path)
    if camera_file_frame(path) == "network":
        raise CameraFileError(f"{path} is a network-frame calibration (no datum: first baseline = 1, not metres); "
                              "expected a world-frame camera network (`calib extrinsic --reference`, or a plant "
                              "with reference targets)")
    unposed = [c.name for c in cams if not c.pose_known]
    if unposed:  # a pose from cameras at the origin would be valid-looking nonsense
        raise CameraFileError(f"{path}: cameras {unposed} have no extrinsics (rvec, tvec); expected a camera "
                              "network file with each camera's pose (from `calib extrinsic`), not intrinsics alone")
    return cams


def _camera_from_dict(d: Any, path: Path, index: int | None) -> CameraModel:
    where = f"camera file {str(path)!r}" + (f", cameras[{index}]" if index is not None else "")
    if not isinstance(d, dict):
        raise CameraFileError(f"{where}: expected a map, got {type(d).__name__}")
    missing = [k for k in ("model", "image_width", "image_height", "camera_matrix") if k not in d]
    if missing:
        raise CameraFileError(f"{where}: missing keys {missing}")
    K = np.asarray(d["camera_matrix"], dtype=float)
    dist = np.asarray(d.get("distortion_coefficients", np.zeros(0)), dtype=float).ravel()
    T = None
    if "rvec" in d and "tvec" in d:
        T = T_from_rvec_tvec(np.asarray(d["rvec"], float).ravel(), np.asarray(d["tvec"], float).ravel())
    theta_max = math.radians(float(d["theta_max_deg"])) if "theta_max_deg" in d else None
    info = {k: v for k, v in d.items() if k not in _CAMERA_KEYS}
    try:
        return CameraModel(str(d.get("name", f"camera{index or 0}")), str(d["model"]), int(d["image_width"]),
                           int(d["image_height"]), K, dist, T, theta_max=theta_max, info=info)
    except ValueError as err:
        raise CameraFileError(f"{where}: {err}") from None


def write_cameras(path, cameras: Iterable[CameraModel], extra: dict[str, Any] | None = None) -> Path:
    """Write a camera network (always as a ``cameras`` sequence, even of one)."""
    return write_camera_file(path, list(cameras), extra)

"""Projection of 10^6 points per camera model, against OpenCV's projectPoints in the same run."""

from __future__ import annotations

import time

import cv2
import numpy as np

from cabletrack.camera import CameraModel
from cabletrack.geometry import T_from_rvec_tvec, rvec_tvec_from_T

N = 1_000_000


def _best(fn, repeat=3):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def run() -> dict:
    rng = np.random.default_rng(0)
    T = T_from_rvec_tvec([0.1, -0.2, 0.05], [0.1, 0.2, 2.0])
    rvec, tvec = rvec_tvec_from_T(T)
    # points in front of the camera, within 60 degrees of the axis
    th = np.arccos(rng.uniform(np.cos(np.radians(60)), 1.0, N))
    ph = rng.uniform(0, 2 * np.pi, N)
    d = rng.uniform(0.5, 5.0, N)
    p_C = d[:, None] * np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    p_W = (p_C - T[:3, 3]) @ T[:3, :3]
    K = np.array([[800.0, 0, 640], [0, 800.0, 512], [0, 0, 1]])
    cams = {
        "pinhole": CameraModel("p", "pinhole", 1280, 1024, K, [-0.21, 0.06, 0.0012, -0.0021, 0.011], T),
        "pinhole8": CameraModel("p8", "pinhole", 1280, 1024, K, [0.3, -0.05, 0.0012, -0.0021, 0.011, 0.45, -0.02, 0.004], T),
        "fisheye": CameraModel("f", "fisheye", 1280, 1024, K * [[0.4], [0.4], [1]] + [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
                               [0.02, -0.005, 0.001, 0.0002], T),
        "omnidir": CameraModel("o", "omnidir", 1280, 1024, K * [[0.4], [0.4], [1]], [-0.12, 0.01, 0.003], T),
    }
    out: dict = {"points": N}
    for name, cam in cams.items():
        t_ours, (uv, valid) = _best(lambda: cam.project(p_W))
        t_jac, _ = _best(lambda: cam.project(p_W, jacobians=True), repeat=1)
        t_unp, _ = _best(lambda: cam.unproject(uv[valid]), repeat=1)
        row = {"cabletrack_project_s": round(t_ours, 4), "cabletrack_project_with_jacobians_s": round(t_jac, 4),
               "cabletrack_unproject_s": round(t_unp, 4), "valid_fraction": float(valid.mean())}
        if name.startswith("pinhole"):
            t_cv, ref = _best(lambda: cv2.projectPoints(p_W, rvec, tvec, cam.K, cam.dist)[0][:, 0])
            row.update(baseline="cv2.projectPoints")
        elif name == "fisheye":
            t_cv, ref = _best(lambda: cv2.fisheye.projectPoints(p_W[:, None], rvec, tvec, cam.K, cam.dist)[0][:, 0])
            row.update(baseline="cv2.fisheye.projectPoints")
        else:  # OpenCV has no Scaramuzza model: the baseline is its pinhole projection of the same points
            t_cv, ref = _best(lambda: cv2.projectPoints(p_W, rvec, tvec, cam.K, None)[0][:, 0])
            row.update(baseline="cv2.projectPoints (pinhole, no distortion: OpenCV has no Scaramuzza model)")
        row["baseline_s"] = round(t_cv, 4)
        row["ratio_ours_to_baseline"] = round(t_ours / t_cv, 2)
        if name != "omnidir":
            row["max_abs_difference_px"] = float(np.max(np.abs(uv[valid] - ref[valid])))
        out[name] = row
    return out

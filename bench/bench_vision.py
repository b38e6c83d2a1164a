"""LED detection time on full-resolution 8-bit frames, full-frame and ROI modes, against two baselines
measured in the same run: OpenCV's fixed threshold + connectedComponentsWithStats (no background
model, no filters, centroids of the binary mask), and reading the frame once (numpy max over it).

Frames: a faint noisy background (black level, sky gradient), 16 LED spots, the sun's saturated disk
with a glare halo and a column smear, and 12 hot pixels, synthesised directly (no renderer) so the
sizes can be any. Times are the median of repeats [ms], wall and CPU (``*_cpu_ms``: process time,
both OpenCV threads counted). The aims (issue 17): full frame <= 10 ms, 16 tracking ROIs <= 5 times
one read of the frame.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
from scipy.special import erf

from cabletrack.vision import detect_leds

SIZES = {"2448x2048": (2048, 2448), "4096x3000": (3000, 4096)}


def _frame(shape, rng):
    H, W = shape
    img = (4.0 + 2.0 * np.linspace(0, 1, H, dtype=np.float32)[:, None]
           + rng.normal(0, 0.6, (H, W)).astype(np.float32))
    truth = np.column_stack([rng.uniform(100, W - 100, 16), rng.uniform(100, H - 100, 16)])
    for u, v in truth:
        x0, y0 = int(u) - 8, int(v) - 8
        xs, ys = np.arange(x0, x0 + 17), np.arange(y0, y0 + 17)
        px = 0.5 * (erf((xs + 0.5 - u) / 1.27) - erf((xs - 0.5 - u) / 1.27))
        py = 0.5 * (erf((ys + 0.5 - v) / 1.27) - erf((ys - 0.5 - v) / 1.27))
        img[y0:y0 + 17, x0:x0 + 17] += 900 * np.outer(py, px)
    cu, cv = W * 0.2, H * 0.25
    y0, y1, x0, x1 = int(cv) - 300, int(cv) + 300, int(cu) - 300, int(cu) + 300
    yy, xx = np.mgrid[y0:y1, x0:x1]
    r2 = (xx - cu) ** 2 + (yy - cv) ** 2
    img[y0:y1, x0:x1] += 100 / (1 + r2 / 144) ** 1.5
    img[y0:y1, x0:x1][r2 < 64] = 255
    img[:, int(cu) - 8:int(cu) + 8] += 9
    img[rng.integers(0, H, 12), rng.integers(0, W, 12)] += 120
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), truth


def _median_ms(fn, repeats, clock=time.perf_counter):
    fn()
    ts = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        ts.append(clock() - t0)
    return round(1e3 * float(np.median(ts)), 3)


def _opencv_baseline(img):
    _, mask = cv2.threshold(img, 20, 255, cv2.THRESH_BINARY)
    return cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)


def run() -> dict:
    rng = np.random.default_rng(0)
    out = {"threads": cv2.getNumThreads(), "frames": {}}
    for name, shape in SIZES.items():
        img, truth = _frame(shape, rng)
        repeats = 7 if img.size < 6e6 else 5
        det = detect_leds(img)
        pred = truth + rng.normal(0, 2.0, truth.shape)
        roi = detect_leds(img, rois=pred, roi_radius_px=20)
        err = np.hypot(det.x[:, None] - truth[None, :, 0], det.y[:, None] - truth[None, :, 1]).min(axis=0)
        cpu = time.process_time  # CPU time: the shared machine's load moves wall times by 2x and more
        out["frames"][name] = {
            "detect_full_ms": _median_ms(lambda: detect_leds(img), repeats),
            "detect_roi16_ms": _median_ms(lambda: detect_leds(img, rois=pred, roi_radius_px=20), repeats),
            "baseline_opencv_threshold_cc_ms": _median_ms(lambda: _opencv_baseline(img), repeats),
            "baseline_numpy_max_ms": _median_ms(lambda: img.max(), repeats),
            "detect_full_cpu_ms": _median_ms(lambda: detect_leds(img), 4 * repeats, cpu),
            "detect_roi16_cpu_ms": _median_ms(lambda: detect_leds(img, rois=pred, roi_radius_px=20), 40, cpu),
            "baseline_opencv_threshold_cc_cpu_ms": _median_ms(lambda: _opencv_baseline(img), 4 * repeats, cpu),
            "baseline_numpy_max_cpu_ms": _median_ms(lambda: img.max(), 40, cpu),
            "blobs_full": len(det), "blobs_roi": len(roi), "leds": len(truth),
            "centroid_rms_px": round(float(np.sqrt(np.mean(err ** 2) / 2)), 4),
        }
        f = out["frames"][name]
        f["roi16_over_one_read_cpu"] = round(f["detect_roi16_cpu_ms"] / max(f["baseline_numpy_max_cpu_ms"], 1e-6), 2)
    return out

"""Pictures of detections: a frame with the blobs (and optionally the truth) drawn on it."""

from __future__ import annotations

import cv2
import numpy as np


def draw_detections(image, detections, *, truth_uv=None, gain: float = 3.0, crop=None, scale: float = 1.0) -> np.ndarray:
    """A BGR picture (h, w, 3) uint8 of a frame with its detections.

    image: (H, W) uint8/uint16 frame; detections: Detections; truth_uv: optional (n, 2) true LED
    positions [px] (green crosses); gain: display brightening of the faint background [1];
    crop: optional (x0, y0, w, h) [px]; scale: resampling of the output [1].
    Blobs are red circles, rejected components orange boxes with their reason.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = (img.astype(np.float32) * (255.0 / max(int(img.max()), 1)))
    disp = np.clip(img.astype(np.float32) * gain, 0, 255).astype(np.uint8)
    x0, y0 = 0, 0
    if crop is not None:
        x0, y0, w, h = (int(v) for v in crop)
        disp = disp[y0:y0 + h, x0:x0 + w]
    out = cv2.cvtColor(disp, cv2.COLOR_GRAY2BGR)
    if scale != 1.0:
        out = cv2.resize(out, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_NEAREST)

    def pt(x, y):
        return int(round((x - x0 + 0.5) * scale - 0.5)), int(round((y - y0 + 0.5) * scale - 0.5))

    rr = max(6, int(8 * scale))
    for x, y, r in zip(detections.rejected_x, detections.rejected_y, detections.rejected_reason):
        u, v = pt(x, y)
        cv2.rectangle(out, (u - rr, v - rr), (u + rr, v + rr), (0, 140, 255), 1, cv2.LINE_AA)
        cv2.putText(out, str(r), (u + rr + 2, v), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 140, 255), 1, cv2.LINE_AA)
    if truth_uv is not None:
        for x, y in np.asarray(truth_uv, float).reshape(-1, 2):
            if np.isfinite(x):
                cv2.drawMarker(out, pt(x, y), (0, 220, 0), cv2.MARKER_CROSS, rr, 1, cv2.LINE_AA)
    for x, y in zip(detections.x, detections.y):
        cv2.circle(out, pt(x, y), rr, (40, 40, 255), 1, cv2.LINE_AA)
    return out

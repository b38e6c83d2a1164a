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


def _stretch(image, black: float = 0.0) -> np.ndarray:
    """Display stretch of a raw frame: sqrt of the signal above black, to 8 bit (the NIR scene is faint)."""
    img = np.asarray(image, np.float32)
    top = 255.0 if image.dtype == np.uint8 else float(2 ** int(np.ceil(np.log2(max(int(image.max()), 2) + 1))) - 1)
    return (255 * np.sqrt(np.clip((img - black) / (top - black), 0, 1))).astype(np.uint8)


def detection_figure(image, detections, *, truth_uv=None, width_px: int = 900, zoom: int | None = None,
                     zoom_center=None, title: str = "") -> np.ndarray:
    """A two-panel BGR picture: the whole frame (downscaled, sqrt-stretched) with the detections,
    and a zoom (nearest-neighbour, ``zoom`` times; default: fit the blobs) around ``zoom_center``
    (default: the centre of the blobs' bounding box).

    Blobs: red circles; true LED positions: green crosses; rejected components that are not hot
    pixels or noise: orange boxes with their reason. Returns (h, w, 3) uint8.
    """
    img = np.asarray(image)
    H, W = img.shape
    black = float(np.percentile(img[:: 8, :: 8], 1))
    disp = _stretch(img, black)
    s = width_px / W
    left = cv2.cvtColor(cv2.resize(disp, None, fx=s, fy=s, interpolation=cv2.INTER_AREA), cv2.COLOR_GRAY2BGR)
    h = left.shape[0]
    if zoom is None:  # fit the blobs with a margin
        span = max(np.ptp(detections.x), np.ptp(detections.y)) + 60 if len(detections) else h
        zoom = int(np.clip(h // span, 1, 8))
    side = h // zoom
    if zoom_center is None:
        zoom_center = ((0.5 * (detections.x.min() + detections.x.max()), 0.5 * (detections.y.min() + detections.y.max()))
                       if len(detections) else (W / 2, H / 2))
    cx, cy = (int(round(c)) for c in zoom_center)
    x0 = int(np.clip(cx - side // 2, 0, W - side))
    y0 = int(np.clip(cy - side // 2, 0, H - side))
    right = cv2.cvtColor(cv2.resize(disp[y0:y0 + side, x0:x0 + side], None, fx=zoom, fy=zoom,
                                    interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR)
    quiet = {"hot_pixel", "too_small", "low_contrast"}

    def mark(panel, sc, ox, oy, r_blob, label):
        def pt(x, y):
            return int(round((x - ox + 0.5) * sc - 0.5)), int(round((y - oy + 0.5) * sc - 0.5))

        placed = []  # label boxes (x0, y0, x1, y1) already drawn: a label that would overlap one is left out
        for x, y, why in zip(detections.rejected_x, detections.rejected_y, detections.rejected_reason):
            if why in quiet:
                continue
            u, v = pt(x, y)
            if 0 <= u < panel.shape[1] and 0 <= v < panel.shape[0]:
                cv2.rectangle(panel, (u - r_blob - 3, v - r_blob - 3), (u + r_blob + 3, v + r_blob + 3), (0, 150, 255), 1,
                              cv2.LINE_AA)
                if label:
                    text = f"rejected: {why}"
                    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
                    # Right of the box, or left of it where the text would run off the panel.
                    tx = u + r_blob + 6 if u + r_blob + 6 + tw < panel.shape[1] else u - r_blob - 6 - tw
                    box = (tx, v + 4 - th, tx + tw, v + 6)
                    if any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in placed):
                        continue
                    placed.append(box)
                    cv2.putText(panel, text, (tx, v + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 150, 255), 1, cv2.LINE_AA)
        if truth_uv is not None:
            for x, y in np.asarray(truth_uv, float).reshape(-1, 2):
                if np.isfinite(x):
                    cv2.drawMarker(panel, pt(x, y), (0, 230, 0), cv2.MARKER_CROSS, 2 * r_blob, 1, cv2.LINE_AA)
        for x, y in zip(detections.x, detections.y):
            cv2.circle(panel, pt(x, y), r_blob, (60, 60, 255), 1, cv2.LINE_AA)

    mark(left, s, 0, 0, 7, True)
    mark(right, zoom, x0, y0, 3 * zoom, False)
    cv2.rectangle(left, (int(x0 * s), int(y0 * s)), (int((x0 + side) * s), int((y0 + side) * s)), (200, 200, 0), 1)
    pad = np.zeros((h - right.shape[0], right.shape[1], 3), np.uint8)
    fig = np.concatenate([left, np.full((h, 6, 3), 255, np.uint8), np.concatenate([right, pad], axis=0)], axis=1)
    if title:
        cv2.putText(fig, title, (10, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1, cv2.LINE_AA)
    cv2.putText(fig, f"zoom x{zoom}: red = detected ({len(detections)}), green = truth", (left.shape[1] + 16, 22),
                cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1, cv2.LINE_AA)
    return fig

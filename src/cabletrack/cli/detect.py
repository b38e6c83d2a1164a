"""`cabletrack detect IMAGE...`: NIR LED blobs of camera frames (x, y, sigma, peak, area, saturation)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from .common import console, fail, print_json


def detect(
    images: list[Path] = typer.Argument(..., help="Frames (PNG/TIFF, 8 or 16 bit grey)."),
    bit_depth: int | None = typer.Option(None, "--bit-depth", help="Bits per pixel of 16-bit files (10, 12, 14, 16; default: inferred)."),
    threshold_sigma: float = typer.Option(5.0, "--threshold-sigma", help="Detection threshold in noise sigmas."),
    draw: Path | None = typer.Option(None, "--draw", help="With one image: write a PNG with the detections drawn on it."),
    json: bool = typer.Option(False, "--json", help="JSON: per image, the blobs and the rejection counts."),
) -> None:
    """Detect LED spots; rejects the sun, its bloom and smear, glints and hot pixels."""
    from cabletrack.vision import DetectorConfig, detect_leds, load_frame

    if draw is not None and len(images) != 1:
        fail("--draw takes exactly one image")
    try:
        cfg = DetectorConfig(threshold_sigma=threshold_sigma).validated()
    except ValueError as err:
        fail(str(err))
    out = []
    for path in images:
        try:
            det = detect_leds(load_frame(path), config=cfg, bit_depth=bit_depth)
        except ValueError as err:
            fail(f"{path}: {err}")
        out.append((path, det))
    if draw is not None:
        import cv2

        from cabletrack.vision.draw import draw_detections

        pic = draw_detections(load_frame(images[0]), out[0][1])
        if not cv2.imwrite(str(draw), pic):
            fail(f"cannot write {draw}")
    if json:
        print_json([{"image": str(p), "blobs": d.to_records(), "rejected": d.info.rejected_counts,
                     "background_dn": d.info.background_dn, "noise_dn": d.info.noise_dn, "bit_depth": d.info.bit_depth}
                    for p, d in out])
        return
    for p, d in out:
        t = Table(title=f"{p}: {len(d)} blobs (background {d.info.background_dn:.1f} DN, noise {d.info.noise_dn:.2f} DN)",
                  box=box.SIMPLE_HEAD)
        for col in ("x [px]", "y [px]", "sigma [px]", "peak [DN]", "area [px]", "SNR", "sat"):
            t.add_column(escape(col), justify="right")
        for r in d.to_records():
            t.add_row(f"{r['x']:.3f}", f"{r['y']:.3f}", f"{r['sigma_px']:.3f}", f"{r['peak']:.0f}", str(r["area"]),
                      f"{r['snr']:.0f}", "yes" if r["saturated"] else "")
        console.print(t)
        if d.info.rejected_counts:
            console.print("rejected: " + ", ".join(f"{k} {v}" for k, v in d.info.rejected_counts.items()))


def register(app: typer.Typer) -> None:
    app.command("detect")(detect)

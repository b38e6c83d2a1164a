"""`cabletrack detect IMAGE...`: NIR LED blobs of camera frames (x, y, sigma, peak, area, saturation)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from cabletrack.exchange.atomic import write_json

from .common import console, fail, parsed, print_json, warn
from .outputs import output_file, write_image
from .quantities import parse_time


def detect(
    images: list[Path] = typer.Argument(..., help="Frames (PNG/TIFF, 8 or 16 bit grey)."),
    bit_depth: int | None = typer.Option(None, "--bit-depth", help="Bits per pixel of 16-bit files (10, 12, 14, 16; default: inferred)."),
    threshold_sigma: float = typer.Option(5.0, "--threshold-sigma", help="Detection threshold in noise sigmas."),
    draw: Path | None = typer.Option(None, "--draw", help="With one image: write a PNG of the frame (and a zoom) with the detections drawn on it."),
    truth: Path | None = typer.Option(None, "--truth", help="With --draw: the render's .truth.json, to draw the true LED positions too."),
    width_px: int = typer.Option(800, "--width-px", help="With --draw: width of the whole-frame panel in pixels."),
    obs: Path | None = typer.Option(None, "--obs", help="Write the frame's observations JSON (the format of `pose solve --observations`): cameras named by --camera or the image stems, blobs as (x, y, sigma_px) triples."),
    camera: list[str] | None = typer.Option(None, "--camera", help="With --obs: the camera of each image, in order (default: the file stems)."),
    time: str | None = typer.Option(None, "--time", help="With --obs: the frame's time, ISO-8601 with an offset."),
    json: bool = typer.Option(False, "--json", help="JSON: per image, the blobs and the rejection counts."),
) -> None:
    """Detect LED spots; rejects the sun, its bloom and smear, glints and hot pixels."""
    from cabletrack.vision import DetectorConfig, detect_leds, load_frame

    if draw is not None and len(images) != 1:
        fail("--draw takes exactly one image")
    if bit_depth is not None and bit_depth not in (8, 10, 12, 14, 16):
        fail(f"--bit-depth {bit_depth}: expected 8, 10, 12, 14 or 16", key="--bit-depth", value=bit_depth,
             expected="8, 10, 12, 14 or 16")
    when = parsed(parse_time, time, "--time").isoformat() if time is not None else None
    draw = output_file(draw, "--draw", suffixes=(".png",), inputs=images)
    obs = output_file(obs, "--obs", suffixes=(".json", ".jsonl"), inputs=images)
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
        for note in det.info.warnings:
            warn(f"{path}: {note}")
    if draw is not None:
        import json as _json

        import cv2
        import numpy as np

        from cabletrack.vision.draw import detection_figure

        uv, title = None, str(images[0].name)
        if truth is not None:
            try:
                tj = _json.loads(Path(truth).read_text())
                if len(tj["cameras"]) != 1:
                    raise ValueError(f"it holds {len(tj['cameras'])} cameras")
                cam_name, cam = next(iter(tj["cameras"].items()))
                uv = np.array([l["uv"] for l in cam["leds"] if l["visible"]], float).reshape(-1, 2)
                title = f"{tj['plant']}, camera {cam_name}, {tj['time']}"
            except (OSError, ValueError, KeyError, TypeError) as err:
                fail(f"--truth {truth}: not a one-camera truth file written by `cabletrack render -o` ({err})")
        pic = detection_figure(load_frame(images[0]), out[0][1], truth_uv=uv, width_px=width_px, title=title)
        write_image(draw, pic, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if obs is not None:
        names = list(camera) if camera else [p.stem for p in images]
        if len(names) != len(images) or len(set(names)) != len(names):
            fail(f"--camera must name each image once, in order: {len(images)} images, got {names}")
        doc = {"time": when, "cameras": {n: [[round(float(x), 4), round(float(y), 4), round(float(sg), 5)]
                                             for x, y, sg in zip(d.x, d.y, d.sigma_px)] for n, (_, d) in zip(names, out)}}
        write_json(obs, doc, indent=None)
    if json:
        print_json([{"image": str(p), "blobs": d.to_records(), "rejected": d.info.rejected_counts,
                     "background_dn": d.info.background_dn, "noise_dn": d.info.noise_dn, "bit_depth": d.info.bit_depth,
                     "warnings": list(d.info.warnings)}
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

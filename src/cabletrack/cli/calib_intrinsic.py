"""`cabletrack calib intrinsic` and `cabletrack calib stability` (registered on the calib group)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Optional

import typer

from cabletrack.cli.common import FAILED, console, err_console, fail, load_plant_or_exit, print_json, warn
from cabletrack.cli.outputs import output_file
from cabletrack.exchange.provenance import provenance

log = logging.getLogger(__name__)


def _checked_images(images: list[Path]) -> list[Path]:
    """The image paths, or a clean exit: every one must exist, and none may be given twice (by
    path or by content: one photograph taken as several views biases the calibration)."""
    import hashlib

    missing = [str(p) for p in images if not p.is_file()]
    if missing:
        fail(f"{len(missing)} image(s) do not exist or are not files: {', '.join(missing[:5])}"
             + (" ..." if len(missing) > 5 else ""), key="IMAGES", value=missing[0], expected="existing image files")
    seen: dict[str, Path] = {}
    dups = []
    for p in images:
        h = hashlib.sha256(p.read_bytes()).hexdigest()
        if h in seen:
            dups.append(f"{p} = {seen[h]}")
        else:
            seen[h] = p
    if dups:
        fail(f"the same image is given more than once ({'; '.join(dups[:5])}): each view must be its own "
             "photograph", key="IMAGES", value=dups[0].split(" = ")[0], expected="distinct images")
    return images



def _cv_numbers(cv: dict | None) -> dict | None:
    if cv is None:
        return None
    return {k: v for k, v in cv.items() if k != "difference_px"}


def summary_pu(res) -> dict | None:
    pu = res.projection_uncertainty
    return None if pu is None else {k: v for k, v in pu.items() if k != "std_px"}


def intrinsic(
    images: list[Path] = typer.Argument(..., help="Calibration images (any format OpenCV reads)."),
    pattern: str = typer.Option(..., "--pattern", help="chessboard | circles | acircles"),
    cols: int = typer.Option(..., "--cols", help="Inner corners (or dots) per row, OpenCV's pattern width."),
    rows: int = typer.Option(..., "--rows", help="Inner corners (or dots) per column, OpenCV's pattern height."),
    spacing_m: float = typer.Option(..., "--spacing-m", help="Square size or dot pitch \\[m]."),
    model: str = typer.Option("pinhole", "--model", help="pinhole | pinhole8 | fisheye | omnidir"),
    output: Path = typer.Option(..., "-o", "--output", help="Camera file to write (.yaml), OpenCV FileStorage."),
    name: str = typer.Option("camera", "--name", help="Camera name written in the file."),
    min_views: Optional[int] = typer.Option(None, "--min-views", help="Fewest usable views (default 3 pinhole, 4 others)."),
    cross_validate: bool = typer.Option(True, "--cross-validate/--no-cross-validate",
                                        help="Calibrate two disjoint halves and compare them."),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Write <output>.coverage.png and <output>.residuals.png."),
    force: bool = typer.Option(False, "--force", help="Replace the output file even when the new result is worse "
                                                      "than the one it holds (fewer views, a larger focal sigma, "
                                                      "another camera)."),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Calibrate one camera's intrinsics from images of a chessboard or a dot grid.

    The output is never written into a folder of the images (a rerun would take the plots for views),
    and an existing file is kept when the new result is worse by its own figures (unless --force)."""
    from cabletrack.calibration.board import Board, detect_views
    from cabletrack.calibration.intrinsic import CALIBRATION_MODELS, CalibrationError, calibrate_intrinsics
    from cabletrack.report.calibration_plots import plot_coverage, plot_residuals
    from cabletrack.camera import write_camera_file

    if model not in CALIBRATION_MODELS:
        fail(f"--model {model!r} is not one of {', '.join(CALIBRATION_MODELS)}")
    try:
        board = Board(pattern, cols, rows, spacing_m)
    except ValueError as err:
        fail(f"bad board: {err}")
    folders = sorted({p.parent for p in images})
    output = output_file(output, "--output", suffixes=(".yaml", ".yml"), inputs=[*images, *folders])
    stem = output.with_suffix("")
    plot_files = ({"coverage_png": output_file(f"{stem}.coverage.png", "--output", inputs=[*images, *folders]),
                   "residuals_png": output_file(f"{stem}.residuals.png", "--output", inputs=[*images, *folders])}
                  if plots else {})
    images = _checked_images(images)
    warnings: list[str] = []
    views, rejected, size = detect_views([(str(p), p) for p in images], board)
    for r in rejected:
        warn(f"{r['view']}: skipped: {r['reason']}", warnings)
    if size is None:
        fail(f"none of the {len(images)} images could be read")
    try:
        res, _ = calibrate_intrinsics(views, board, model, size, name=name, min_views=min_views,
                                      cross_validate=cross_validate, rejected=rejected)
    except CalibrationError as err:
        msg = str(err)
        if output.exists():
            msg += f" (the existing {output} is left untouched)"
        fail(msg)
    for r in res.views_rejected[len(rejected):]:
        warn(f"{r['view']}: rejected: {r['reason']}", warnings)
    if output.exists():
        from cabletrack.calibration.validation import worse_than
        from cabletrack.camera import read_camera_file

        try:
            previous = read_camera_file(output)
        except ValueError:
            previous = []  # not a camera file we can read: replaced (it held nothing to compare)
        why = worse_than(previous[0], res.camera, len(res.views_used), res.std_by_name) if len(previous) == 1 else []
        if why and not force:
            fail(f"{output} holds a better calibration than this run's ({'; '.join(why)}); it is kept. Give "
                 "another -o, or --force to replace it", FAILED, key="--output", value=output,
                 expected="a new file, or --force to replace a better calibration")
        if why:
            warn(f"--force: {output} replaced although {'; '.join(why)}", warnings)
    plot_paths = {}
    if plots:
        plot_paths = {"coverage_png": str(plot_coverage(res, plot_files["coverage_png"])),
                      "residuals_png": str(plot_residuals(res, plot_files["residuals_png"]))}
    extra: dict[str, Any] = {
        "rms_px": res.rms_px,
        "per_view_rms_px": [res.per_view_rms_px[v] for v in res.views_used],
        "parameter_names": res.parameter_names,
        "parameters": res.parameters,
        "parameter_std": res.std,
        "std": res.std_by_name,
        "views_used": res.views_used,
        "views_rejected": res.views_rejected,
        "cross_validation": _cv_numbers(res.cross_validation),
        "projection_uncertainty": summary_pu(res),
        "provenance": provenance(
            settings={"pattern": pattern, "cols": cols, "rows": rows, "spacing_m": spacing_m, "model": model,
                      "min_views": res.info.get("min_views"), "cross_validate": cross_validate,
                      "solver": res.info.get("solver", "")},
            inputs=[p for p in images if p.is_file()]),
    }
    try:
        write_camera_file(output, res.camera, extra=extra)
    except (OSError, ValueError) as err:
        fail(f"cannot write {output}: {err}")
    summary = res.summary()
    summary["cross_validation"] = _cv_numbers(res.cross_validation)
    summary["output"] = str(output)
    summary["warnings"] = warnings
    summary.update(plot_paths)
    if as_json:
        print_json(summary)
        return
    from rich.table import Table

    console.print(f"[bold]{name}[/] ({model}), {size[0]} x {size[1]} px: RMS {res.rms_px:.4f} px over "
                  f"{len(res.views_used)} views, {len(res.views_rejected)} rejected -> {output}", highlight=False)
    used = set(res.views_used)
    how: dict[str, int] = {}
    for v in views:
        if v.name in used:
            how[v.detector] = how.get(v.detector, 0) + 1
    console.print("views used, found by: " + ", ".join(f"{k} {n}" for k, n in how.items())
                  + (f"; rejected: {len(res.views_rejected)} (reasons above)" if res.views_rejected else ""),
                  highlight=False)
    t = Table("parameter", "value", "std")
    for n, v, s in zip(res.parameter_names, res.parameters, res.std):
        t.add_row(n, f"{v:.6g}", f"{s:.2g}")
    console.print(t)
    pu = res.projection_uncertainty
    if pu:
        console.print(f"projection uncertainty (1 sigma, detection noise): median {pu['median_px_covered']:.3f} px, "
                      f"max {pu['max_px_covered']:.3f} px where corners were seen; max {pu['max_px']:.3f} px over the "
                      "whole image", highlight=False)
    cv = res.cross_validation or {}
    if cv.get("done"):
        console.print(f"cross-validation (two halves): max {cv['max_px_covered']:.3f} px, RMS "
                      f"{cv['rms_px_covered']:.3f} px where corners were seen; max {cv['max_px']:.3f} px over "
                      f"the whole image (rotation fitted: {cv.get('max_px_covered_rotation_fitted', float('nan')):.3f}"
                      " px)", highlight=False)
    elif cv:
        console.print(f"cross-validation not done: {cv.get('reason')}", highlight=False)


def stability(
    reference: Path = typer.Option(..., "--reference", help="Reference camera file (.yaml)."),
    sessions: Path = typer.Option(..., "--sessions", help="CSV with header path,time,housing_temperature_c."),
    plant: str = typer.Option(..., "--plant", help="Plant preset name or TOML file."),
    camera: str = typer.Option(..., "--camera", help="Camera name in the plant."),
    step: str = typer.Option("1h", "--step", help="Trajectory time step (pandas offset, e.g. 15min, 1h)."),
    year: int = typer.Option(2026, "--year", help="Year of the receiver's trajectory."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="PNG of the differences against temperature."),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Compare calibration sessions of one camera with a reference, over the plant's LED trajectory."""
    from cabletrack.calibration.stability import stability_study
    from cabletrack.report.calibration_plots import plot_stability

    p = load_plant_or_exit(plant)
    try:
        p.camera(camera)
        res = stability_study(reference, sessions, p, camera, step=step, year=year)
    except ValueError as err:
        fail(str(err))
    if plot is not None:
        plot_stability(res, plot)
    out = {"camera": camera, "plant": p.name, "reference": str(reference), "sessions": res.rows(), "info": res.info,
           "worst": {"max_dx_px": float(max(res.max_dx_px)), "max_dy_px": float(max(res.max_dy_px))},
           "plot": str(plot) if plot else None}
    if as_json:
        print_json(out)
        return
    from rich.table import Table

    t = Table("session", "time", "T \\[degC]", "max |dx| \\[px]", "max |dy| \\[px]", "RMS dx \\[px]", "RMS dy \\[px]",
              "points")
    for r in res.rows():
        t.add_row(r["session"], str(r["time"] or ""), f"{r['housing_temperature_c']:.1f}", f"{r['max_dx_px']:.3f}",
                  f"{r['max_dy_px']:.3f}", f"{r['rms_dx_px']:.3f}", f"{r['rms_dy_px']:.3f}", str(r["n_points"]))
    console.print(t)
    console.print(f"{res.info['points_in_reference_image']} of {res.info['points_total']} LED positions "
                  f"({res.info['leds']} LEDs x {res.info['trajectory_times']} times) in the image", highlight=False)


def register(app: typer.Typer) -> None:
    """Add `intrinsic` and `stability` to the `calib` group."""
    app.command("intrinsic")(intrinsic)
    app.command("stability")(stability)

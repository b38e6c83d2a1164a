"""`cabletrack calib extrinsic`: self-calibration of the camera network (bundle adjustment + datum)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from .common import FAILED, console, fail, load_plant_or_exit, print_json, warn
from .outputs import output_file, save_figure

# Beyond these a coordinate is not in metres: a plant's targets lie within a few hundred metres of its origin,
# a receiver's LEDs within a few metres of its centre; millimetres give values a thousand times larger.
_MAX_WORLD_M = 2000.0
_MAX_LAYOUT_M = 50.0
_MAX_DATUM_RMS_M = 0.05  # a reference fit worse than 5 cm is a failed datum (surveys are good to mm)


def register(app: typer.Typer) -> None:
    app.command("extrinsic")(extrinsic)


def extrinsic(
    observations: Path = typer.Option(..., "--observations", help="JSON Lines file, or a MultiCamSelfCal folder."),
    fmt: str = typer.Option(None, "--format", help="mcsc | jsonl (default: a folder is mcsc, a file jsonl)."),
    intrinsics: Path = typer.Option(None, "--intrinsics", help="Camera file (YAML) with every camera's intrinsics; "
                                    "without it the focal length, principal point and k1, k2 are self-calibrated."),
    reference: Path = typer.Option(None, "--reference", help="Reference targets CSV id,x_m,y_m,z_m[,sigma_m] in W "
                                   "(their ids are static points in the observations)."),
    layout: Path = typer.Option(None, "--layout", help="LED layout CSV id,x_m,y_m,z_m of the rigid body seen in "
                                "every frame (the receiver); gives the scale."),
    plant: str = typer.Option(None, "--plant", help="Take the LED layout (and reference targets, if any) from this plant."),
    output: Path = typer.Option(..., "-o", "--output", help="Camera network file to write (.yaml)."),
    plot: Path = typer.Option(None, "--plot", help="Write a 3-D plot of cameras and points (PNG)."),
    every_nth: int = typer.Option(1, "--every-nth", min=1, help="Use every n-th frame only."),
    threshold_px: float = typer.Option(None, "--threshold-px", help="Initial RANSAC/outlier threshold [px]."),
    force: bool = typer.Option(False, "--force", help="Replace a world-frame output file with a network-frame "
                               "result (no datum)."),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Self-calibrate the camera network from multi-camera LED observations and write the network file.

    Without a datum the result is in the frame of the reference camera with its first baseline of
    length 1; with --reference it is in the world frame W, with each camera's standard deviations.
    """
    from cabletrack.calibration.network import CalibrationError, calibrate_network
    from cabletrack.calibration.observations import Intrinsics, read_observation_set
    from cabletrack.exchange.targets import read_targets

    if fmt is not None and fmt not in ("mcsc", "jsonl"):
        fail(f"--format must be 'mcsc' or 'jsonl', got {fmt!r}", key="--format", value=fmt, expected="mcsc or jsonl")
    inputs = [observations, intrinsics, reference, layout]
    output = output_file(output, "--output", suffixes=(".yaml", ".yml"), inputs=inputs)
    plot = output_file(plot, "--plot", suffixes=(".png",), inputs=inputs)
    ref = None
    lay = None
    try:
        p = load_plant_or_exit(plant) if plant is not None else None
        if reference is not None:
            ref = read_targets(reference).by_id(default_sigma_m=0.001)
            _check_metres("--reference", reference, np.array([x for x, _ in ref.values()]), _world_extent_m(p))
        if p is not None:
            lay = {str(i): np.asarray(x) for i, x in zip(p.led_ids, p.led_positions_m)}
            if ref is None and p.reference_targets:
                ref = {str(t.id): (np.asarray(t.position_m), t.sigma_m) for t in p.reference_targets}
        if layout is not None:
            t = read_targets(layout)
            _check_metres("--layout", layout, t.positions_m, _MAX_LAYOUT_M)
            lay = {str(i): x for i, x in zip(t.ids, t.positions_m)}
        obs = read_observation_set(observations, format=fmt, static_ids=tuple(ref) if ref else ())
        if every_nth > 1:
            obs = obs.every_nth_frame(every_nth)
        intr = None
        if intrinsics is not None:
            from cabletrack.camera import read_camera_file

            cams = read_camera_file(intrinsics)
            # pinhole cameras as before; fisheye and omnidir ones as camera models (the bundle takes every model)
            intr = {c.name: Intrinsics(np.array(c.K), np.array(c.dist), c.width, c.height) if c.model == "pinhole"
                    else c for c in cams}
            missing = [n for n in obs.camera_names if n not in intr]
            if missing:
                fail(f"{intrinsics} has no intrinsics for cameras {missing} (it has {sorted(intr)})")
    except (ValueError, OSError) as err:
        fail(str(err))
    if obs.n_obs == 0:
        fail(f"{observations}: no observations")
    warnings: list[str] = []
    skipped = int(obs.source.get("skipped_blobs", 0) or 0)
    if skipped:
        warn(f"{observations}: {skipped} blob(s) dropped (a NaN or null pixel coordinate, or several blobs "
             "without identity in one camera)", warnings)
    frame = "world" if ref else "network"
    from cabletrack.camera.io import camera_file_frame

    old = camera_file_frame(output)
    if old == "world" and frame != "world" and not force:
        fail(f"--output {output} holds a world-frame network; this run has no datum (no --reference, no plant "
             "targets) and would replace it with a network-frame result (baseline 1); give --reference, another "
             "-o, or --force", key="--output", value=output, expected="a new file, or --force to replace a "
             "world-frame file with a network-frame one")
    t0 = time.perf_counter()
    try:
        from .progress import spinner

        with spinner(f"bundle adjustment of {len(obs.camera_names)} cameras, {obs.n_obs} observations",
                     enabled=not as_json):
            res, _ = calibrate_network(obs, intrinsics=intr, reference=ref, layout=lay, threshold_px=threshold_px)
    except CalibrationError as err:
        fail(str(err))
    except ValueError as err:
        fail(f"calibration failed: {err}")
    elapsed = time.perf_counter() - t0
    if res.world is not None and np.isfinite(res.world.similarity.rms_m) and res.world.similarity.rms_m > _MAX_DATUM_RMS_M:
        rms = res.world.similarity.rms_m
        fail(f"the reference targets fit the calibrated network to {rms:.3g} m RMS (expected at most "
             f"{_MAX_DATUM_RMS_M} m): a failed datum" + (" (the targets look like millimetres)" if rms > 10 else "")
             + f"; {output} was not written", FAILED, key="--reference", value=reference,
             expected=f"targets that fit the network to {_MAX_DATUM_RMS_M} m")
    try:
        _write_network(output, res, obs, observations, fmt, intrinsics, reference, layout, plant)
        if plot is not None:
            _plot(plot, res)
    except (ValueError, OSError) as err:
        fail(f"cannot write the result: {err}")
    st = res.stats
    data = {"cameras": res.camera_names, "frame": res.frame,
            "mean_reprojection_px": st["mean_reprojection_px"], "rms_reprojection_px": st["rms_reprojection_px"],
            "std_reprojection_px": st["std_reprojection_px"], "median_reprojection_px": st["median_reprojection_px"],
            "per_camera_mean_px": dict(zip(res.camera_names, st["per_camera_mean_px"])),
            "per_camera_rms_px": dict(zip(res.camera_names, st["per_camera_rms_px"])),
            "points": st["points"], "observations_used": st["observations_used"], "outliers": st["outliers"],
            "unusable_observations": st["unusable_observations"],
            "reference_camera": res.reference_camera,
            "centres": dict(zip(res.camera_names, res.centres.tolist())),
            "focal_px": dict(zip(res.camera_names, res.K[:, 0, 0].tolist())),
            "time_s": elapsed, "output": str(output)}
    if res.world is not None:
        data["centre_std_m"] = dict(zip(res.camera_names, res.world.centre_std_m.tolist()))
        data["rotation_std_rad"] = dict(zip(res.camera_names, res.world.rotation_std_rad.tolist()))
        data["datum"] = res.datum
    if plot is not None:
        data["plot"] = str(plot)
    data["warnings"] = warnings
    if as_json:
        print_json(data)
        return
    t = Table(title=f"camera network ({res.frame} frame), {st['observations_used']} observations, "
                    f"{st['outliers']} outliers, {st['points']} points, {elapsed:.1f} s", box=box.SIMPLE_HEAD)
    for col in ("camera", "centre x y z", "f [px]", "mean [px]") + (("centre sigma [mm]",) if res.world else ()):
        t.add_column(escape(col), justify="right")
    for k, n in enumerate(res.camera_names):
        row = [n, " ".join(f"{v:+.4f}" for v in res.centres[k]), f"{res.K[k, 0, 0]:.1f}",
               f"{st['per_camera_mean_px'][k]:.3f}"]
        if res.world is not None:
            row.append(" ".join(f"{1e3 * v:.2f}" for v in res.world.centre_std_m[k]))
        t.add_row(*row)
    console.print(t)
    console.print(f"mean reprojection error {st['mean_reprojection_px']:.3f} px, rms {st['rms_reprojection_px']:.3f} px; "
                  f"wrote {escape(str(output))}", highlight=False)


def _write_network(path: Path, res, obs, observations, fmt, intrinsics, reference, layout, plant) -> None:
    """Write with cabletrack.camera.write_camera_file (temp file + rename: a failure leaves any old file)."""
    from cabletrack.camera import CameraModel, write_camera_file
    from cabletrack.exchange.provenance import provenance
    from cabletrack.geometry.transforms import T_from_rvec_tvec

    cams = []
    obs = res.observations if res.observations is not None else obs
    for k, n in enumerate(res.camera_names):
        info = {"mean_reprojection_px": res.stats["per_camera_mean_px"][k], "rms_px": res.stats["per_camera_rms_px"][k],
                "observations_used": int(np.sum(res.used & (obs.cam == k)))}
        if res.cov_pose is not None:
            info["pose_covariance"] = res.cov_pose[k]
            info["rvec_std_rad"] = np.sqrt(np.diag(res.cov_pose[k])[:3]).reshape(3, 1)
            info["tvec_std_m" if res.frame == "world" else "tvec_std"] = np.sqrt(np.diag(res.cov_pose[k])[3:]).reshape(3, 1)
        if res.world is not None:
            info["centre_std_m"] = res.world.centre_std_m[k].reshape(3, 1)
        if res.intrinsics_std is not None:
            info["intrinsics_std"] = {nm: float(v) for nm, v in zip(res.free_intrinsics, res.intrinsics_std[k])}
        W, H = (int(v) for v in obs.image_size[k])
        if W <= 0 or H <= 0:
            W, H = int(round(2 * res.K[k, 0, 2] + 1)), int(round(2 * res.K[k, 1, 2] + 1))
        model, dist = ("pinhole", res.dist[k]) if res.cameras is None else (res.cameras[k].model, res.cameras[k].dist)
        cams.append(CameraModel(n, model, W, H, res.K[k], dist, T_from_rvec_tvec(res.rvec[k], res.tvec[k]), info=info))
    extra = {"frame": res.frame,
             "frame_note": ("world frame W (docs/conventions.md) from the reference targets" if res.frame == "world" else
                            f"frame of camera {res.reference_camera}, scale: first baseline = 1 (no datum)"),
             "mean_reprojection_px": res.stats["mean_reprojection_px"],
             "rms_px": res.stats["rms_reprojection_px"],
             "per_camera_mean_px": np.asarray(res.stats["per_camera_mean_px"]),
             "observations_used": res.stats["observations_used"], "outliers": res.stats["outliers"],
             "points": res.stats["points"],
             "provenance": provenance(
                 settings={"format": str(fmt or obs.source.get("format")),
                           "intrinsics": str(intrinsics or "self-calibrated"), "reference": str(reference or ""),
                           "layout": str(layout or (f"plant {plant}" if plant else "")),
                           "free_intrinsics": ",".join(res.free_intrinsics) or "none",
                           "method": "cabletrack.calibration.network.calibrate_network"},
                 inputs=[observations, intrinsics, reference, layout, plant])}
    if res.world is not None:
        extra["datum_target_rms_m"] = res.world.similarity.rms_m
    write_camera_file(path, cams, extra=extra)


def _plot(path: Path, res) -> None:
    from matplotlib.figure import Figure  # not pyplot: the backend of a caller's session stays

    from cabletrack.geometry.transforms import R_from_rvec

    fin = np.isfinite(res.X[:, 0])
    static = (res.observations.point_frame < 0) if res.observations is not None else np.zeros(len(fin), bool)
    T = res.X[fin & static]
    X = res.X[fin & ~static]
    C = res.centres
    R = R_from_rvec(res.rvec)
    span = float(np.ptp(np.vstack([X, T, C]), axis=0).max())
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    if len(X):
        ax.scatter(X[:, 0], X[:, 1], X[:, 2], s=1, c="0.5", alpha=0.5, label=f"{len(X)} points")
    if len(T):
        ax.scatter(T[:, 0], T[:, 1], T[:, 2], s=40, marker="^", c="tab:blue", label=f"{len(T)} fixed targets")
    ax.scatter(C[:, 0], C[:, 1], C[:, 2], s=30, c="tab:red", label="cameras")
    for k, n in enumerate(res.camera_names):
        axis = R[k][2] * 0.1 * span  # optical axis (camera z) in the output frame
        ax.plot([C[k, 0], C[k, 0] + axis[0]], [C[k, 1], C[k, 1] + axis[1]], [C[k, 2], C[k, 2] + axis[2]], c="tab:red")
        ax.text(C[k, 0], C[k, 1], C[k, 2], n, fontsize=7)
    allp = np.vstack([X, T, C])
    ax.set_box_aspect(np.maximum(np.ptp(allp, axis=0), 1e-3 * span))
    unit = "m" if res.frame == "world" else "(baseline = 1)"
    ax.set_xlabel(f"x {unit}")
    ax.set_ylabel(f"y {unit}")
    ax.set_zlabel(f"z {unit}")
    ax.set_title(f"camera network ({res.frame} frame): mean reprojection {res.stats['mean_reprojection_px']:.3f} px")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _world_extent_m(p) -> float:
    """The largest coordinate plausible for a reference target of plant ``p`` (or of any plant) [m]."""
    if p is None:
        return _MAX_WORLD_M
    pts = [p.workspace.min_m, p.workspace.max_m] + [c.position_m for c in p.cameras] + \
          [t.position_m for t in p.reference_targets]
    return 10.0 * max(float(np.max(np.abs(np.asarray(pts, float)))), 1.0)


def _check_metres(key: str, path, X: np.ndarray, limit_m: float) -> None:
    """Refuse target coordinates larger than ``limit_m`` [m] (a file in millimetres, most likely)."""
    X = np.asarray(X, float).reshape(-1, 3)
    big = float(np.max(np.abs(X))) if X.size else 0.0
    if big > limit_m:
        fail(f"{key} {path}: coordinates up to {big:.4g} m, larger than the {limit_m:.4g} m expected here: the "
             "file looks like millimetres; expected metres (columns x_m, y_m, z_m)",
             key=key, value=path, expected=f"coordinates in metres, within {limit_m:.4g} m")

"""`cabletrack pose ...`: the receiver's pose from LED blobs (solve), from images, and its accuracy map."""

from __future__ import annotations

import json as _json
import math
from pathlib import Path

import numpy as np
import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from cabletrack.exchange.atomic import write_text

from .common import FAILED, console, err_console, fail, load_plant_or_exit, parsed, print_json, warn
from .outputs import output_file, save_figure
from .quantities import parse_duration

app = typer.Typer(no_args_is_help=True, help="Receiver pose: LED identification, multi-camera solve, accuracy.")


def _setup(plant: str | None, cameras: Path | None, targets: Path | None):
    """Cameras and LED layout from --plant, or --cameras + --targets (either may override the plant's)."""
    from cabletrack.pose import LedLayout

    if plant is None and (cameras is None or targets is None):
        fail("give --plant P, or both --cameras network.yaml and --targets leds.csv")
    p = load_plant_or_exit(plant) if plant is not None else None
    try:
        if cameras is not None:
            from cabletrack.camera import read_camera_network
            from cabletrack.camera.io import CameraFileError

            try:
                cams = read_camera_network(cameras)
            except CameraFileError as err:
                fail(str(err), key="--cameras", value=cameras,
                     expected="a camera network file in the world frame W with every camera's rvec and tvec")
        else:
            from cabletrack.camera import cameras_from_plant

            cams = cameras_from_plant(p)
        if targets is not None:
            from cabletrack.exchange.targets import read_targets

            t = read_targets(targets)
            ids, pos = t.ids, t.positions_m
            if len(pos) < 4:
                fail(f"{targets}: at least 4 LEDs are needed, got {len(pos)}")
            if p is not None and len(pos) == len(p.led_positions_m) and np.array_equal(ids, p.led_ids):
                layout = LedLayout.from_plant(p)
                layout.positions_m = pos
            else:  # no emission cones known: every LED taken as visible from every camera
                layout = LedLayout(pos, np.zeros_like(pos), np.full(len(pos), math.pi), ids)
        else:
            layout = LedLayout.from_plant(p)
    except (ValueError, OSError) as err:
        fail(str(err))
    if not cams:
        fail("the camera network has no cameras")
    return p, cams, layout


def _row(res, info, T_true=None) -> dict:
    d = res.to_json()
    d["mode"] = info.get("mode")
    d["time_ms"] = round(1e3 * info.get("time_s", float("nan")), 3)
    if info.get("rejected_blobs"):
        d["rejected_blobs"] = info["rejected_blobs"]
    if info.get("spin_ambiguity_rad"):
        d["spin_ambiguity_deg"] = math.degrees(info["spin_ambiguity_rad"])
    if np.all(np.isfinite(res.covariance)):
        d["position_sigma_m"] = np.sqrt(np.diag(res.covariance)[3:]).tolist()
    return d


def _print_results(rows: list[dict], title: str) -> None:
    t = Table(title=title, box=box.SIMPLE_HEAD)
    for col in ("#", "ok", "position E N U [m]", "axis E N U", "sigma [mm]", "cams", "LEDs", "rms [px]", "mode", "reason"):
        t.add_column(escape(col), justify="right", no_wrap=col != "reason")
    for k, r in enumerate(rows):
        pos = r.get("position_m")
        R = r.get("rotation_matrix")
        sig = r.get("position_sigma_m")
        t.add_row(str(k), "yes" if r["valid"] else "no",
                  "" if pos is None else f"{pos[0]:+.4f} {pos[1]:+.4f} {pos[2]:.4f}",
                  "" if R is None else f"{R[0][2]:+.4f} {R[1][2]:+.4f} {R[2][2]:+.4f}",
                  "" if sig is None else " ".join(f"{1e3 * s:.2f}" for s in sig),
                  str(r["cameras_used"]), str(r["leds_used"]),
                  "" if r.get("rms_px") is None else f"{r['rms_px']:.3f}", {"tracking": "track", "cold start": "cold"}.get(r.get("mode"), str(r.get("mode"))),
                  r.get("reason", ""))
    console.print(t)


@app.command("solve")
def solve(
    plant: str | None = typer.Option(None, "--plant", help="Preset or TOML file (cameras and LEDs)."),
    cameras: Path | None = typer.Option(None, "--cameras", help="Camera network file (OpenCV YAML)."),
    targets: Path | None = typer.Option(None, "--targets", help="LED layout CSV id,x_m,y_m,z_m in R."),
    observations: Path = typer.Option(..., "--observations", help="Blobs: one frame JSON, or JSON Lines."),
    prior: Path | None = typer.Option(None, "--prior", help="Pose JSON to start tracking from (else cold start)."),
    sigma_px: float = typer.Option(0.5, "--sigma-px", help="Centroid sigma for blobs that carry none [px]."),
    json: bool = typer.Option(False, "--json", help="One pose result JSON per frame (JSON Lines for several)."),
) -> None:
    """Identify the LEDs and solve the receiver's pose over all cameras at once, frame by frame.

    Each valid pose is the prior of the next frame (tracking); an invalid one starts a cold start.
    """
    from cabletrack.pose import estimate_pose
    from cabletrack.exchange.observations import read_observations
    from cabletrack.pose.io import read_pose

    if not sigma_px > 0:
        fail(f"--sigma-px must be positive, got {sigma_px}")
    p, cams, layout = _setup(plant, cameras, targets)
    try:
        frames = read_observations(observations)
        T_prior = read_pose(prior) if prior is not None else None
    except (ValueError, OSError) as err:
        fail(str(err))
    if not frames:
        fail(f"{observations}: no frames")
    rows = []
    for k, obs in enumerate(frames):
        try:
            res, info = estimate_pose(cams, None, obs, T_prior, layout=layout, sigma_px=sigma_px)
        except ValueError as err:
            fail(f"frame {k}: {err}")
        row = _row(res, info)
        row["time"] = obs.time
        rows.append(row)
        if res.valid:
            T_prior = res.T_W_R
    if json:
        if len(rows) == 1:
            print_json(rows[0])
        else:
            from .common import _jsonable

            for r in rows:
                typer.echo(_json.dumps(_jsonable(r)))
        return
    _print_results(rows, f"receiver pose from {observations.name}")
    if not all(r["valid"] for r in rows):
        raise typer.Exit(1)


@app.command("from-images")
def from_images(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    images: list[Path] = typer.Argument(..., help="One frame per camera, named <camera name>.<ext> (e.g. e-low.png)."),
    prior: Path | None = typer.Option(None, "--prior", help="Pose JSON to start tracking from (else cold start)."),
    json: bool = typer.Option(False, "--json", help="The pose result as JSON."),
) -> None:
    """Detect the LED blobs in the frames, identify them and solve the pose."""
    from cabletrack.pose import estimate_pose, observations_from_images
    from cabletrack.pose.io import read_pose

    p, cams, layout = _setup(plant, None, None)
    names = {c.name for c in cams}
    by_cam = {}
    for path in images:
        name = path.stem
        if name not in names:
            fail(f"{path}: the file name must be a camera name ({sorted(names)}), got {name!r}")
        by_cam[name] = path
    notes: list[str] = []
    try:
        obs = observations_from_images(cams, by_cam, warnings=notes)
        T_prior = read_pose(prior) if prior is not None else None
        res, info = estimate_pose(cams, None, obs, T_prior, layout=layout)
    except (ValueError, OSError) as err:
        fail(str(err))
    row = _row(res, info)
    row["blobs"] = {n: int(len(v)) for n, v in obs.uv.items()}
    for note in notes:
        warn(note)
    row["warnings"] = notes
    if json:
        print_json(row)
        return
    _print_results([row], "receiver pose from images")
    if not res.valid:
        raise typer.Exit(1)


@app.command("simulate")
def simulate(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    time: str | None = typer.Option(None, "--time", help="ISO-8601 time with offset: the receiver at its aim pose."),
    date: str | None = typer.Option(None, "--date", help="A local day YYYY-MM-DD (with --step): JSON Lines."),
    step: str = typer.Option("1h", "--step", help="Step over the day, with its unit (30min, 1h)."),
    noise_px: float = typer.Option(0.2, "--noise-px", help="Centroid noise per axis [px]."),
    spurious: float = typer.Option(0.0, "--spurious", help="Mean spurious blobs per camera."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    output: Path = typer.Option(..., "--output", "-o", help="Observations file to write (.json or .jsonl)."),
    truth: Path | None = typer.Option(None, "--truth", help="Also write the true poses (JSON Lines)."),
    json: bool = typer.Option(False, "--json", help="Print a summary as JSON."),
) -> None:
    """Fast-mode observations of the receiver at its aim pose(s), for trying `pose solve`."""
    from cabletrack.camera import cameras_from_plant
    from cabletrack.optics import trajectory
    from cabletrack.pose import LedLayout, PoseResult
    from cabletrack.exchange.observations import write_observations
    from cabletrack.sim.observations import simulate_trajectory

    from .quantities import times_from_options

    output = output_file(output, "--output", suffixes=(".json", ".jsonl"))
    truth = output_file(truth, "--truth")
    p = load_plant_or_exit(plant)
    times = parsed(times_from_options, time, date, step, p.site.timezone)
    idx, a = trajectory(p, times)
    if len(idx) == 0:
        fail("the sun is not trackable at the given time(s)", FAILED)
    cams = cameras_from_plant(p)
    frames = simulate_trajectory(cams, LedLayout.from_plant(p), a.T_W_R, np.random.default_rng(seed), times=idx,
                                 noise_px=noise_px, spurious=spurious)
    write_observations(output, frames, decimals=4)
    if truth is not None:
        lines = []
        for T in a.T_W_R:
            r = PoseResult.invalid("", 0, T)
            r.valid = True
            d = r.to_json()
            lines.append(_json.dumps({k: d[k] for k in ("position_m", "quaternion_xyzw", "rotation_matrix")}))
        write_text(truth, "\n".join(lines) + "\n")
    summary = {"frames": len(frames), "output": str(output), "blobs": [f.n_blobs for f in frames]}
    if json:
        print_json(summary)
    else:
        console.print(f"wrote {len(frames)} frame(s) to {output} ({sum(summary['blobs'])} blobs)")


@app.command("accuracy")
def accuracy(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    noise_px: float = typer.Option(0.2, "--noise-px", help="Centroid noise per axis [px]."),
    step: str = typer.Option("2h", "--step", help="Step of the year's trajectory, with its unit (2h, 1D)."),
    grid: int = typer.Option(5, "--grid", help="Grid points per axis of the plant's workspace box."),
    reachable_grid: int = typer.Option(9, "--reachable-grid",
                                       help="Grid points per axis for the working volume: the box's poses "
                                            "the robot holds against the design wind, clear of the "
                                            "mirror field (0: skip)."),
    calibration_error: bool = typer.Option(False, "--calibration-error",
                                           help="Cameras off by 3 mm and 0.1 mrad (per axis, 1 sigma)."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    plot: Path | None = typer.Option(None, "--plot", help="PNG of the accuracy map."),
    json: bool = typer.Option(False, "--json", help="Machine-readable summaries."),
) -> None:
    """Accuracy map: p50/p95/max position and orientation error vs the Cramer-Rao bound, NEES.

    Three sets of true poses: the year's trajectories, a grid of the workspace box, and the working
    volume (a finer grid of the box kept where the robot holds the aimed receiver)."""
    from cabletrack.camera import cameras_from_plant
    from cabletrack.optics import year_trajectory
    from cabletrack.pose import LedLayout
    from cabletrack.report.pose_accuracy import accuracy_figure
    from cabletrack.sim.accuracy import accuracy_study, grid_poses, perturb_cameras, reachable_grid_poses

    if not noise_px > 0:
        fail(f"--noise-px must be positive, got {noise_px}")
    if grid < 2:
        fail(f"--grid must be 2 or more, got {grid}")
    if reachable_grid == 1 or reachable_grid < 0:
        fail(f"--reachable-grid must be 0 (skip) or 2 or more, got {reachable_grid}")
    delta = parsed(parse_duration, step, "--step", maximum_s=31 * 86400.0)
    plot = output_file(plot, "--plot", suffixes=(".png",))
    p = load_plant_or_exit(plant)
    cams = cameras_from_plant(p)
    if not cams:
        fail(f"plant {p.name!r} has no cameras")
    layout = LedLayout.from_plant(p)
    rng = np.random.default_rng(seed)
    used = perturb_cameras(cams, rng) if calibration_error else None
    sig = (1e-4, 0.003) if calibration_error else None
    try:
        _, a = year_trajectory(p, step=delta)
    except ValueError as err:
        fail(str(err))
    from .progress import progress, spinner

    def study(label, T):
        with progress(f"{label} (poses)", enabled=not json, total=len(T)) as cb:
            return accuracy_study(cams, layout, T, rng, cameras_used=used, noise_px=noise_px, camera_pose_sigma=sig,
                                  progress=cb)

    studies = {"year": study("the year's trajectory", a.T_W_R), "grid": study("the workspace grid", grid_poses(p, (grid, grid, grid)))}
    if reachable_grid:
        with spinner(f"the working volume: {reachable_grid}^3 poses against the design wind", enabled=not json):
            T_reach = reachable_grid_poses(p, (reachable_grid,) * 3)
        if len(T_reach):
            studies["volume"] = study("the working volume", T_reach)
        else:
            err_console.print(f"no pose of the {reachable_grid}^3 grid is held by the robot clear of the field: "
                              "the working volume is empty",
                              highlight=False)
    out = {k: s.summary() for k, s in studies.items()}
    out["settings"] = {"plant": p.name, "noise_px": noise_px, "step": step, "grid": grid,
                       "reachable_grid": reachable_grid,
                       "calibration_error": calibration_error, "seed": seed}
    if plot is not None:
        names = {"year": f"year ({step})", "volume": f"working volume ({reachable_grid}^3 grid, held poses)"}
        save_figure(accuracy_figure({names[k]: s for k, s in studies.items() if k in names}, f"{p.name}: {noise_px} px"),
                    plot)
    if json:
        print_json(out)
        return
    t = Table(title=f"{p.name}: pose accuracy, {noise_px} px noise" + (", calibration errors" if calibration_error else ""),
              box=box.SIMPLE_HEAD)
    for col in ("set", "poses", "valid", "pos p50 [mm]", "pos p95 [mm]", "pos max [mm]", "CRB pos p95 [mm]",
                "axis p95 [mrad]", "CRB axis p95 [mrad]", "spin p95 [mrad]", "NEES mean", "efficiency"):
        t.add_column(escape(col), justify="right")
    for k, s in studies.items():
        m = out[k]
        t.add_row(k, str(m["poses"]), str(m["valid"]), f"{1e3 * m['position_error_m']['p50']:.2f}",
                  f"{1e3 * m['position_error_m']['p95']:.2f}", f"{1e3 * m['position_error_m']['max']:.2f}",
                  f"{1e3 * m['crb_position_m']['p95']:.2f}", f"{1e3 * m['axis_error_rad']['p95']:.3f}",
                  f"{1e3 * m['crb_axis_rad']['p95']:.3f}", f"{1e3 * m['spin_error_rad']['p95']:.3f}",
                  f"{m['nees_mean']:.2f}", f"{m['position_efficiency']:.2f}")
    console.print(t)
    for k in studies:
        reasons = {}
        for r, n in out[k]["invalid_reasons"].items():
            key = r.split(":")[0]
            reasons[key] = reasons.get(key, 0) + n
        if reasons:
            console.print(f"{k}: invalid: " + ", ".join(f"{r} x{n}" for r, n in sorted(reasons.items())), highlight=False)
    if plot is not None:
        console.print(f"plot: {plot}")

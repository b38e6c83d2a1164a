"""`cabletrack render`: virtual NIR camera images of the plant; `cabletrack render coverage`: for each
camera and LED, the fraction of a day it is seen.

The plain form renders (a typer callback with ``invoke_without_command=True``)::

    cabletrack render --plant mosaic-30m --camera n-low --time 2026-12-21T11:40:00Z -o view.png
    cabletrack render --plant mosaic-30m --all --time 2026-03-21T13:00:00Z -o sheet.png
    cabletrack render coverage --plant mosaic-30m --date 2026-03-21 -o coverage.png
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from cabletrack.exchange.atomic import write_json
from cabletrack.exchange.provenance import provenance

from .common import FAILED, console, fail, fail_bad, load_plant_or_exit, parsed, print_json
from .outputs import output_file, output_folder, save_figure, write_image
from .quantities import parse_date, parse_duration, parse_floats

app = typer.Typer(invoke_without_command=True, no_args_is_help=False,
                  help="Render what a camera sees (LEDs, sun, glints, receiver, cables, towers) with the truth; "
                       "'render coverage' for the day's LED visibility per camera.")


def _parse_pose(text: str) -> np.ndarray:
    from .quantities import parse_pose_deg

    return parsed(parse_pose_deg, text, "--pose-deg")


def _one_time(time: str | None):
    """The UTC Timestamp of a --time option (ISO-8601 with an offset), or a clean error."""
    from .quantities import times_from_options

    if time is None:
        fail("give --time ISO-8601 with an offset, e.g. 2026-03-21T13:00:00Z")
    return parsed(times_from_options, time, None, "1h", "UTC")[0]


def _check_camera(p, name: str) -> None:
    names = [c.name for c in p.cameras]
    if name not in names:
        fail(f"unknown camera {name!r}; the cameras of {p.name} are {names}")


def _save_figure(fig, output: Path) -> None:
    """Write a matplotlib figure as PNG through a temporary file (a failure never clobbers output)."""
    save_figure(fig, output)


def _sensor(bits: int, exposure_s: float | None, gain: float = 1.0):
    from cabletrack.sim.render import SensorModel

    if bits not in (8, 12, 16):
        fail(f"--bits must be 8, 12 or 16, got {bits}")
    if not 0.1 <= gain <= 64:
        fail(f"--gain must be 0.1 to 64, got {gain}")
    kw = {"bit_depth": bits, "gain": gain}
    if exposure_s is not None:
        if not 0 < exposure_s < 1:
            fail(f"--exposure-s must be in (0, 1) s, got {exposure_s}")
        kw["exposure_s"] = exposure_s
    return SensorModel(**kw)


def _truth_rows(r) -> list[dict]:
    L = r.leds
    return [{"id": str(L.ids[i]), "uv": L.uv[i].tolist(), "visible": bool(L.visible[i]), "hidden_by": str(L.hidden_by[i]),
             "distance_m": float(L.distance_m[i]), "emission_angle_deg": float(np.degrees(L.emission_angle_rad[i])),
             "peak_dn": float(L.peak_e[i] / r.sensor.electrons_per_dn), "snr": float(L.snr[i]),
             "saturated": bool(L.saturated[i]), "clutter": str(L.clutter[i]), "well_exposed": bool(L.well_exposed[i])}
            for i in range(len(L.ids))]


def _write_png(path: Path, img: np.ndarray) -> None:
    try:
        write_image(path, img)
    except ValueError as err:
        fail(str(err), key="--output", value=path, expected="a .png file name")


def _contact_sheet(results, cols: int = 4, scale: float = 0.25) -> np.ndarray:
    import cv2

    tiles = []
    for r in results:
        im = r.image
        if im.dtype != np.uint8:
            im = (im.astype(np.float32) * (255.0 / r.sensor.max_dn)).astype(np.uint8)
        t = cv2.resize(im, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        t = cv2.cvtColor(t, cv2.COLOR_GRAY2BGR)
        t = np.clip(t.astype(np.float32) * 3, 0, 255).astype(np.uint8)  # the background is faint
        for i in np.flatnonzero(r.leds.visible):
            u, v = r.leds.uv[i] * scale
            cv2.circle(t, (int(u), int(v)), 6, (0, 200, 0), 1, cv2.LINE_AA)
        cv2.putText(t, r.camera.name, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 200, 255), 2, cv2.LINE_AA)
        tiles.append(t)
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // cols)
    sheet = np.zeros((rows * h, cols * w, 3), np.uint8)
    for k, t in enumerate(tiles):
        sheet[(k // cols) * h:(k // cols) * h + t.shape[0], (k % cols) * w:(k % cols) * w + t.shape[1]] = t
    return sheet


@app.callback()
def render(
    ctx: typer.Context,
    plant: str | None = typer.Option(None, "--plant", help="Preset or TOML file."),
    camera: str | None = typer.Option(None, "--camera", help="Camera name (see `cabletrack plant show`)."),
    all_cameras: bool = typer.Option(False, "--all", help="Every camera, as one contact sheet (-o) and one truth list."),
    time: str | None = typer.Option(None, "--time", help="ISO-8601 time with an offset (sets the sun and the target pose)."),
    pose: str | None = typer.Option(None, "--pose-deg", help="Receiver pose T_W_R: x,y,z [m] then optionally rx,ry,rz, the rotation vector [deg] (default: the target pose at --time)."),
    old_pose: str | None = typer.Option(None, "--pose", hidden=True),
    output: Path | None = typer.Option(None, "-o", "--output", help="PNG to write (the raw frame; with --all a contact sheet)."),
    frames: Path | None = typer.Option(None, "--frames", help="Folder to write each camera's raw frame as <camera>.png (with its truth in <camera>.truth.json)."),
    bits: int = typer.Option(8, "--bits", help="Sensor bit depth: 8, 12 or 16."),
    exposure_s: float | None = typer.Option(None, "--exposure-s", help="Exposure time in seconds (default 20e-6)."),
    gain: float = typer.Option(1.0, "--gain", help="Analog gain (1: the full well maps to the largest code)."),
    auto_exp: bool = typer.Option(False, "--auto-exposure", help="Per camera, expose the brightest visible LED to 60 % of full well."),
    no_sun: bool = typer.Option(False, "--no-sun", help="No sun (indoor bench, night): dark sky, stow pose unless --pose-deg."),
    seed: int = typer.Option(0, "--seed", help="Noise seed."),
    json: bool = typer.Option(False, "--json", help="Print the truth (per LED: uv, visible, hidden_by, SNR...) as JSON."),
) -> None:
    """Render one camera's view (or all) of the plant at a time, with the LED truth."""
    if ctx.invoked_subcommand is not None:
        return
    if plant is None:
        console.print(ctx.get_help())
        fail("give --plant (and --camera NAME or --all, --time, -o)")
    output = output_file(output, "--output", suffixes=(".png",))
    frames = output_folder(frames, "--frames")
    p = load_plant_or_exit(plant)
    if (camera is None) == (not all_cameras):
        fail(f"give either --camera NAME or --all; the cameras of {p.name} are {[c.name for c in p.cameras]}")
    if camera is not None:
        _check_camera(p, camera)
    ts = _one_time(time)
    from dataclasses import replace

    from cabletrack.sim.render import auto_exposure, receiver_pose, render_view, sun_vector_at

    s = None if no_sun else sun_vector_at(p, ts)
    if old_pose is not None:
        from .quantities import POSE_DEG, renamed_option

        fail_bad(renamed_option("--pose", "--pose-deg", POSE_DEG))
    if pose is not None:
        T, note = _parse_pose(pose), "pose given"
    else:
        T, note = receiver_pose(p, s)
        note = note or "target pose"
    if auto_exp and exposure_s is not None:
        fail("give --exposure-s or --auto-exposure, not both")
    sensor = _sensor(bits, exposure_s, gain)
    names = [c.name for c in p.cameras] if all_cameras else [camera]
    results = []
    for k, n in enumerate(names):
        sk = replace(sensor, exposure_s=auto_exposure(p, n, T, sensor=sensor)) if auto_exp else sensor
        results.append(render_view(p, n, T, s, sensor=sk, seed=seed + k))
    prov = provenance(settings={"plant": p.name, "time": ts.isoformat(), "pose": note, "seed": seed,
                                "sensor": sensor.__dict__, "auto_exposure": auto_exp, "sun": not no_sun},
                      inputs=[plant])

    def truth_doc(rs):
        return {"plant": p.name, "time": ts.isoformat(), "pose": note, "T_W_R": T.tolist(),
                "sun_vector": None if s is None else s.tolist(), "seed": seed,
                "cameras": {r.camera.name: {"sensor": r.sensor.__dict__,
                                            "sun_uv": None if r.sun_uv is None else r.sun_uv.tolist(),
                                            "glints_uv": r.glints_uv.tolist(), "leds": _truth_rows(r)} for r in rs},
                "provenance": prov}

    if frames is not None:
        for r in results:
            _write_png(frames / f"{r.camera.name}.png", r.image)
            write_json(frames / f"{r.camera.name}.truth.json", truth_doc([r]), indent=1, final_newline=False)
    if output is not None:
        _write_png(output, _contact_sheet(results) if all_cameras else results[0].image)
        truth_path = output.with_suffix(".truth.json")
        write_json(truth_path, truth_doc(results), indent=1, final_newline=False)
    if json:
        print_json({"plant": p.name, "time": ts.isoformat(), "pose": note, "T_W_R": T, "output": str(output) if output else None,
                    "cameras": {r.camera.name: {"sun_uv": r.sun_uv, "glints_uv": r.glints_uv, "leds": _truth_rows(r)}
                                for r in results}})
        return
    console.print(f"{p.name} at {ts.isoformat()}: receiver centre {np.round(T[:3, 3], 3).tolist()} m ({note}); "
                  f"sun vector {'none' if s is None else np.round(s, 3).tolist()}")
    t = Table(box=box.SIMPLE_HEAD)
    for col in ("camera", "visible", "well exposed", "hidden", "sun in view", "glints", "peak [DN] min..max",
                "exposure [us]"):
        t.add_column(escape(col), justify="right")
    for r in results:
        L = r.leds
        hid = {}
        for h in L.hidden_by[~L.visible]:
            hid[h.split(":")[0]] = hid.get(h.split(":")[0], 0) + 1
        pk = L.peak_e[L.visible] / r.sensor.electrons_per_dn
        t.add_row(r.camera.name, str(int(L.visible.sum())), str(int(L.well_exposed.sum())),
                  ", ".join(f"{k} {v}" for k, v in sorted(hid.items())), "yes" if r.sun_uv is not None else "no",
                  str(len(r.glints_uv)), f"{pk.min():.0f}..{pk.max():.0f}" if len(pk) else "-",
                  f"{1e6 * r.sensor.exposure_s:.3g}")
    console.print(t)
    if output is not None:
        console.print(f"wrote {output} and {output.with_suffix('.truth.json')}")


@app.command("coverage")
def coverage(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    date: str = typer.Option(..., "--date", help="Local day YYYY-MM-DD at the site."),
    step: str = typer.Option("15min", "--step", help="Time step over the day's trackable times."),
    min_snr: float = typer.Option(20.0, "--min-snr", help="An LED counts as seen when visible with an expected peak SNR at least this."),
    output: Path | None = typer.Option(None, "-o", "--output", help="PNG of the camera x LED coverage."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """For each camera and LED, the fraction of the day's trackable times it is seen (geometry and brightness)."""
    output = output_file(output, "--output", suffixes=(".png",))
    delta = parsed(parse_duration, step, "--step", maximum_s=86400.0)
    p = load_plant_or_exit(plant)
    from cabletrack.camera import cameras_from_plant
    from cabletrack.optics import day_trajectory
    from cabletrack.sim.render import SceneModel, SensorModel, expected_peak_snr, led_flux_e, led_visibility

    try:
        times, a = day_trajectory(p, parsed(parse_date, date, "--date").isoformat(), delta)
    except ValueError as err:
        fail(str(err))
    if len(times) == 0:
        fail(f"the sun is not trackable at any time on {date} at {p.name}'s site", FAILED)
    sensor, scene = SensorModel(), SceneModel()
    cams = cameras_from_plant(p)
    seen = np.zeros((len(cams), len(p.receiver.leds)))
    hidden_counts = [dict() for _ in cams]
    for k, T in enumerate(a.T_W_R):
        for c, (cam, pc) in enumerate(zip(cams, p.cameras)):
            v = led_visibility(p, cam, T, scene=scene)
            snr = expected_peak_snr(sensor, led_flux_e(p, sensor, scene, pc.focal_length_m, v["distance_m"],
                                                       np.cos(v["emission_angle_rad"])))
            ok = (v["hidden_by"] == "") & (snr >= min_snr)
            seen[c] += ok
            for h in v["hidden_by"]:
                if h:
                    key = h.split(":")[0]
                    hidden_counts[c][key] = hidden_counts[c].get(key, 0) + 1
    frac = seen / len(times)
    if output is not None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(10, 4.2))
        ax = fig.subplots()
        im = ax.imshow(100 * frac, vmin=0, vmax=100, cmap="viridis", aspect="auto")
        ax.set_xticks(range(len(p.led_ids)), [str(i) for i in p.led_ids])
        ax.set_yticks(range(len(cams)), [c.name for c in cams])
        ax.set_xlabel("LED id")
        ax.set_title(f"{p.name}, {date}: share of the {len(times)} trackable times ({step}) each LED is seen")
        for c in range(len(cams)):
            for i in range(len(p.led_ids)):
                ax.text(i, c, f"{100 * frac[c, i]:.0f}", ha="center", va="center", fontsize=7,
                        color="w" if frac[c, i] < 0.6 else "k")
        fig.colorbar(im, ax=ax, label="% of the day")
        fig.tight_layout()
        _save_figure(fig, output)
    if json:
        print_json({"plant": p.name, "date": date, "step": step, "n_times": len(times), "min_snr": min_snr,
                    "led_ids": p.led_ids, "cameras": [c.name for c in cams], "fraction_seen": frac,
                    "hidden_counts": dict(zip([c.name for c in cams], hidden_counts)),
                    "plot": str(output) if output else None})
        return
    t = Table(title=f"{p.name} {date}: % of {len(times)} trackable times each LED is seen (SNR >= {min_snr:g})",
              box=box.SIMPLE_HEAD)
    t.add_column("camera")
    for i in p.led_ids:
        t.add_column(str(i), justify="right")
    t.add_column("occluder", no_wrap=True)
    for c, cam in enumerate(cams):
        top = sorted(((k, v) for k, v in hidden_counts[c].items() if k != "facing_away"), key=lambda kv: -kv[1])[:1]
        t.add_row(cam.name, *[f"{100 * f:.0f}" for f in frac[c]], ", ".join(f"{k}" for k, _ in top) or "-")
    console.print(t)
    if output is not None:
        console.print(f"wrote {output}")


@app.command("accuracy")
def accuracy(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    camera: str = typer.Option(..., "--camera", help="Camera name."),
    time: str = typer.Option(..., "--time", help="ISO-8601 time with an offset (sun and target pose)."),
    seeds: int = typer.Option(2, "--seeds", help="Noise realisations per brightness level."),
    output: Path | None = typer.Option(None, "-o", "--output", help="PNG of the error and the reported sigma against SNR."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Detector centroid error against the renderer's truth, binned by SNR (the LED brightness is scaled)."""
    from cabletrack.sim.render import receiver_pose, sun_vector_at
    from cabletrack.sim.render_accuracy import centroid_error_vs_snr

    output = output_file(output, "--output", suffixes=(".png",))
    p = load_plant_or_exit(plant)
    _check_camera(p, camera)
    ts = _one_time(time)
    if not 1 <= seeds <= 50:
        fail(f"--seeds must be 1 to 50, got {seeds}")
    s = sun_vector_at(p, ts)
    T, _ = receiver_pose(p, s)
    res = centroid_error_vs_snr(p, camera, T, s, n_seeds=seeds)
    rows = [dict(zip(("snr_lo", "snr_hi", "n", "found_fraction", "rms_error_px", "rms_reported_sigma_px"), b))
            for b in res["bins"]]
    if output is not None:
        from matplotlib.figure import Figure

        ok = res["found"]
        e = np.hypot(*res["error_px"][ok].T) / np.sqrt(2)
        fig = Figure(figsize=(6.5, 4))
        ax = fig.subplots()
        ax.loglog(res["snr"][ok], e, ".", ms=3, alpha=0.5, label="|error| / sqrt 2 per LED")
        mid = [np.sqrt(max(r["snr_lo"], 3) * min(r["snr_hi"], 400)) for r in rows]
        ax.loglog(mid, [r["rms_error_px"] for r in rows], "o-", label="RMS error per axis")
        ax.loglog(mid, [r["rms_reported_sigma_px"] for r in rows], "s--", label="reported sigma (RMS)")
        ax.axhline(0.05, color="k", lw=0.8, ls=":", label="0.05 px requirement")
        ax.set_xlabel("peak SNR (truth)")
        ax.set_ylabel("centroid error [px]")
        ax.set_title(f"{p.name} {camera} {ts.isoformat()}", fontsize=9)
        ax.legend(fontsize=8)
        fig.tight_layout()
        _save_figure(fig, output)
    if json:
        print_json({"plant": p.name, "camera": camera, "time": ts.isoformat(), "bins": rows,
                    "plot": str(output) if output else None})
        return
    t = Table(title=f"{p.name} {camera} {ts.isoformat()}: centroid error against the truth", box=box.SIMPLE_HEAD)
    for col in ("peak SNR", "LEDs", "found", "RMS error [px]", "reported sigma [px]"):
        t.add_column(escape(col), justify="right")
    for r in rows:
        hi = "+" if r["snr_hi"] > 1e6 else f"{r['snr_hi']:g}"
        t.add_row(f"{r['snr_lo']:g}..{hi}", str(r["n"]), f"{100 * r['found_fraction']:.0f} %",
                  f"{r['rms_error_px']:.4f}", f"{r['rms_reported_sigma_px']:.4f}")
    console.print(t)
    if output is not None:
        console.print(f"wrote {output}")


@app.command("scan")
def scan(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    date: list[str] = typer.Option(..., "--date", help="Local day YYYY-MM-DD (repeat for several days)."),
    start: str = typer.Option("08:00", "--start", help="First local time of each day, HH:MM."),
    end: str = typer.Option("18:00", "--end", help="Last local time of each day, HH:MM."),
    step: str = typer.Option("90min", "--step", help="Time step."),
    camera: list[str] | None = typer.Option(None, "--camera", help="Cameras (repeat; default all)."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Render every camera over days, detect, and compare with the truth: centroid RMS of the
    well-exposed LEDs, misses, and false blobs (sun, bloom, glints)."""
    import pandas as pd

    from cabletrack.sim.render_accuracy import detection_scan

    delta = parsed(parse_duration, step, "--step", maximum_s=86400.0)
    days = [parsed(parse_date, d, "--date").isoformat() for d in date]
    p = load_plant_or_exit(plant)
    names = [c.name for c in p.cameras]
    for c in camera or []:
        _check_camera(p, c)
    times = []
    for d in days:
        try:
            a = pd.Timestamp(f"{d} {start}").tz_localize(p.site.timezone)
            b = pd.Timestamp(f"{d} {end}").tz_localize(p.site.timezone)
            times.append(pd.date_range(a, b, freq=delta).tz_convert("UTC"))
        except ValueError as err:
            fail(f"bad --date/--start/--end/--step ({d} {start}..{end} every {step}): {err}")
    idx = times[0].append(times[1:]) if len(times) > 1 else times[0]
    res = detection_scan(p, idx, camera or None)
    summary = {k: res[k] for k in ("frames", "sun_frames", "glint_frames", "well_exposed", "missed", "false_blobs")}
    summary["rms_px_per_axis"] = res["rms_px"]
    if json:
        print_json({"plant": p.name, "dates": date, "step": step, **summary, "cases": res["cases"]})
        return
    t = Table(title=f"{p.name}: detection against the truth, {len(idx)} times x {len(camera or names)} cameras",
              box=box.SIMPLE_HEAD)
    for col in ("frames", "sun in view", "glints", "well-exposed LEDs", "missed", "false blobs", "RMS [px/axis]"):
        t.add_column(escape(col), justify="right")
    t.add_row(*(str(summary[k]) for k in ("frames", "sun_frames", "glint_frames", "well_exposed", "missed",
                                          "false_blobs")), f"{res['rms_px']:.4f}")
    console.print(t)
    for c in res["cases"][:20]:
        console.print(f"  {c[0]} {c[1]}: {c[2]} at ({c[3]:.1f}, {c[4]:.1f})")

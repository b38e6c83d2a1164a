"""`cabletrack cdpr ...`: the cable robot's inverse and forward kinematics and its workspace."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from .common import FAILED, _json_requested, console, fail, fail_bad, load_plant_or_exit, parsed, print_json, warn
from .outputs import output_file
from .quantities import parse_duration, parse_floats

app = typer.Typer(no_args_is_help=True, help="Cable robot: inverse/forward kinematics with sagging elastic cables, "
                                              "tension distribution, workspace.")


def _floats(text: str, n: int, name: str) -> np.ndarray:
    """``n`` finite comma-separated numbers; ``name`` is the option followed by what they are, with units."""
    key, _, what = name.partition(" ")
    return np.array(parsed(parse_floats, text.replace(";", ",").strip(","), key, counts=(n,),
                           what=what.strip("()") or "numbers"), dtype=float)


def _pose_from_text(text: str, key: str, old: str | None = None) -> np.ndarray:
    """The pose of a --pose-deg style option; ``old``: the value of its old radian-era name (an error)."""
    from .quantities import POSE_DEG, parse_pose_deg, renamed_option

    if old is not None:
        fail_bad(renamed_option(key.replace("-deg", ""), key, POSE_DEG))
    return parsed(parse_pose_deg, text, key)


def _aim_pose(p, time: str) -> np.ndarray:
    from cabletrack.optics import trajectory

    from .quantities import times_from_options

    times = parsed(times_from_options, time, None, "1min", p.site.timezone)
    _, a = trajectory(p, times, trackable_only=False)
    if not a.trackable[0]:
        fail(f"the sun is not trackable at {time}: {a.reason[0]}")
    return a.T_W_R[0]


def _pose_dict(T) -> dict:
    from cabletrack.geometry import quat_xyzw_from_R, rvec_from_R

    return {"position_m": T[:3, 3], "rotation_vector_rad": rvec_from_R(T[:3, :3]),
            "quaternion_xyzw": quat_xyzw_from_R(T[:3, :3]), "axis": T[:3, 2], "T_W_R": T}


def _robot_or_exit(p):
    if not p.has_cable_robot:
        fail(f"plant {p.name!r} has no cables (a bench without a robot); choose a plant with [[cables]]")


@app.command("ik")
def ik_cmd(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    time: str | None = typer.Option(None, "--time", help="ISO-8601 time with offset: the aim pose for the sun then."),
    pose: str | None = typer.Option(None, "--pose-deg", help="Receiver pose T_W_R: x,y,z [m] then optionally rx,ry,rz, the rotation vector [deg]."),
    old_pose: str | None = typer.Option(None, "--pose", hidden=True),
    model: str = typer.Option("catenary", "--model", help="catenary | elastic | straight."),
    wind: str | None = typer.Option(None, "--wind", help="vx,vy,vz [m/s]: wind velocity in W (where the air goes)."),
    shape_points: int = typer.Option(0, "--shape-points", help="With --json: points along each cable's shape (0: none)."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Inverse kinematics: tensions, unstretched lengths, drum angles and sag of every cable at a pose."""
    from cabletrack.cdpr import inverse_kinematics
    from cabletrack.cdpr.ik import MODELS

    p = load_plant_or_exit(plant)
    _robot_or_exit(p)
    if model not in MODELS:
        fail(f"--model must be one of {', '.join(MODELS)}, got {model!r}")
    if old_pose is not None:
        _pose_from_text(old_pose, "--pose-deg", old_pose)
    if (time is None) == (pose is None):
        fail("give either --time ISO-8601 (the aim pose) or --pose-deg x,y,z[,rx,ry,rz]")
    T = _aim_pose(p, time) if time is not None else _pose_from_text(pose, "--pose-deg")
    v = None if wind is None else _floats(wind, 3, "--wind")
    r = inverse_kinematics(p, T, model=model, wind_velocity=v)
    names = [c.name for c in p.cables]
    cables = [{"name": names[i], "tension_attachment_n": r.tensions[i], "tension_exit_n": r.tension_exit[i],
               "unstretched_length_m": r.unstretched_lengths[i], "free_length_m": r.free_lengths[i],
               "pulley_wrap_m": r.unstretched_lengths[i] - r.free_lengths[i], "chord_m": r.chord_lengths[i],
               "drum_angle_rad": r.drum_angles[i], "sag_m": r.sag_m[i], "exit_point_m": r.exit_points_m[i],
               "tangent_exit": r.tangent_exit[i], "tangent_attachment": r.tangent_attachment[i]} for i in range(len(names))]
    if shape_points < 0 or shape_points == 1 or shape_points > 10000:
        fail(f"--shape-points must be 0 or 2 to 10000, got {shape_points}")
    if shape_points:
        shapes = r.cable_shapes(shape_points)
        for i, c in enumerate(cables):
            c["shape_m"] = shapes[i]
    out = {"plant": p.name, "model": model, "pose": _pose_dict(T), "feasible": bool(r.feasible), "reason": str(r.reason),
           "residual_n": float(r.residual_n), "iterations": int(r.iterations), "wind_velocity_m_s": v,
           "load_wrench": r.wrench, "cables": cables}
    if json:
        print_json(out)
        return
    t = Table(title=f"{p.name}: inverse kinematics ({model}), centre {np.round(T[:3, 3], 3).tolist()} m, "
                    f"axis {np.round(T[:3, 2], 3).tolist()}", box=box.SIMPLE_HEAD)
    for col in ("cable", "T attach [N]", "T exit [N]", "L0 [m]", "wrap [mm]", "chord [m]", "free-chord [mm]",
                "drum [rad]", "sag [m]"):
        t.add_column(escape(col), justify="right")
    for c in cables:
        t.add_row(c["name"], f"{c['tension_attachment_n']:.0f}", f"{c['tension_exit_n']:.0f}",
                  f"{c['unstretched_length_m']:.4f}", f"{1000 * c['pulley_wrap_m']:.1f}", f"{c['chord_m']:.4f}",
                  f"{1000 * (c['free_length_m'] - c['chord_m']):+.1f}", f"{c['drum_angle_rad']:.3f}",
                  f"{c['sag_m']:.3f}")
    console.print(t)
    status = "feasible" if r.feasible else f"NOT feasible: {r.reason}"
    console.print(f"{status}; equilibrium residual {float(r.residual_n):.2e} N after {int(r.iterations)} iterations")
    if not r.feasible:
        raise typer.Exit(1)


@app.command("fk")
def fk_cmd(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    lengths: str = typer.Option(..., "--lengths", help="Comma-separated unstretched lengths [m], one per cable, paid out from each exit."),
    prior: str | None = typer.Option(None, "--prior-deg", help="A nearby pose to start from: x,y,z [m] then optionally rx,ry,rz, the rotation vector [deg] (default: a straight-cable fit of the lengths)."),
    old_prior: str | None = typer.Option(None, "--prior", hidden=True),
    prior_time: str | None = typer.Option(None, "--prior-time", help="Start from the aim pose at this ISO-8601 time."),
    model: str = typer.Option("catenary", "--model", help="catenary | elastic."),
    wind: str | None = typer.Option(None, "--wind", help="vx,vy,vz [m/s]."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Forward kinematics: the equilibrium pose and tensions for given cable lengths and loads."""
    from cabletrack.cdpr import forward_kinematics
    from cabletrack.cdpr.fk import FK_MODELS

    p = load_plant_or_exit(plant)
    _robot_or_exit(p)
    if model not in FK_MODELS:
        fail(f"--model must be one of {', '.join(FK_MODELS)}, got {model!r}")
    L = _floats(lengths, len(p.cables), "--lengths")
    lo, hi = p.cable.length_min_m, p.cable.length_max_m
    out_of_range = [f"{c.name} {v:g} m" for c, v in zip(p.cables, L) if not lo <= v <= hi]
    if out_of_range:
        fail(f"--lengths: {', '.join(out_of_range)} outside the winches' range [{lo:g}, {hi:g}] m of {p.name}",
             key="--lengths", value=lengths, expected=f"lengths in [{lo:g}, {hi:g}] m (cable.length_min_m, length_max_m)")
    if old_prior is not None:
        _pose_from_text(old_prior, "--prior-deg", old_prior)
    if prior is not None and prior_time is not None:
        fail("give at most one of --prior-deg and --prior-time")
    if prior is not None:
        T0 = _pose_from_text(prior, "--prior-deg")
    elif prior_time is not None:
        T0 = _aim_pose(p, prior_time)
    else:
        from cabletrack.cdpr.fk import geometric_prior

        T0 = geometric_prior(p, L)
    v = None if wind is None else _floats(wind, 3, "--wind")
    f, info = forward_kinematics(p, L, T0, model=model, wind_velocity=v)
    names = [c.name for c in p.cables]
    problems, warnings = _fk_plausibility(p, f, names) if info.converged else ([], [])
    out = {"plant": p.name, "model": model, "converged": bool(info.converged), "plausible": not problems,
           "problems": problems, "warnings": warnings, "reason": str(info.reason),
           "iterations": int(info.iterations), "residual_force_n": float(info.residual_force_n),
           "residual_moment_nm": float(info.residual_moment_nm), "pose": _pose_dict(f.T_W_R),
           "cables": [{"name": n, "tension_attachment_n": f.tensions[i], "tension_exit_n": f.tension_exit[i],
                       "slack": bool(f.slack[i])} for i, n in enumerate(names)]}
    if json:
        print_json(out)
        if not info.converged or problems:
            raise typer.Exit(1)
        return
    c = f.T_W_R[:3, 3]
    console.print(f"{p.name}: forward kinematics ({model}) from the prior {np.round(T0[:3, 3], 3).tolist()} m")
    console.print(f"centre {np.round(c, 6).tolist()} m, axis {np.round(f.T_W_R[:3, 2], 6).tolist()}")
    t = Table(box=box.SIMPLE_HEAD)
    for col in ("cable", "T attach [N]", "T exit [N]", "slack"):
        t.add_column(escape(col), justify="right")
    for i, n in enumerate(names):
        t.add_row(n, f"{f.tensions[i]:.1f}", f"{f.tension_exit[i]:.1f}", "yes" if f.slack[i] else "")
    console.print(t)
    if info.converged:
        console.print(f"converged in {int(info.iterations)} iterations; residual {float(info.residual_force_n):.1e} N, "
                      f"{float(info.residual_moment_nm):.1e} N m")
        for w in warnings:
            warn(w)
        if problems:
            fail("not a state the plant can be in: " + "; ".join(problems), FAILED, key="--lengths", value=lengths,
                 expected="lengths whose equilibrium keeps the tensions within the rope's limit, above ground")
    else:
        console.print(f"NOT converged: {info.reason}")
        raise typer.Exit(1)


def _fk_plausibility(p, f, names) -> tuple[list[str], list[str]]:
    """(problems, warnings) of a converged equilibrium against the plant's limits: tensions above the
    rope's safe working load or a receiver below the ground are problems (the lengths are not a state
    the plant can be in); outside the workspace box, or slack cables, are warnings."""
    problems, warnings = [], []
    t = np.maximum(np.asarray(f.tensions, float), np.asarray(f.tension_exit, float))
    hi = p.cable.tension_max_n
    over = [f"{n} {v:.3g} N" for n, v in zip(names, t) if v > hi]
    if over:
        problems.append(f"tensions above the safe working load {hi:g} N (cable.tension_max_n): {', '.join(over)}")
    c = f.T_W_R[:3, 3]
    if c[2] < 0:
        problems.append(f"the receiver's centre is {-c[2]:.3g} m below the ground (z = {c[2]:.3g} m)")
    if not bool(p.workspace.contains(c)):
        warnings.append(f"the receiver's centre {np.round(c, 3).tolist()} m is outside the workspace "
                        f"{list(p.workspace.min_m)} .. {list(p.workspace.max_m)} m")
    slack = [n for n, s in zip(names, f.slack) if s]
    if slack:
        warnings.append(f"slack cables: {', '.join(slack)}")
    low = [f"{n} {v:.3g} N" for n, v in zip(names, t) if not f.slack[names.index(n)] and v < p.cable.tension_min_n]
    if low:
        warnings.append(f"tensions below cable.tension_min_n {p.cable.tension_min_n:g} N: {', '.join(low)}")
    return problems, warnings


@app.command("workspace")
def workspace_cmd(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    step: str = typer.Option("15min", "--step", help="Step of the year's trajectory."),
    year: int = typer.Option(2026, "--year", help="Year of the trajectory."),
    directions: int = typer.Option(16, "--directions", help="Wind directions sampled (any horizontal direction)."),
    wind: float | None = typer.Option(None, "--wind", help="Wind speed [m/s] (default the site's design wind)."),
    spin_deg: float = typer.Option(0.0, "--spin-deg", help="Constant spin of the receiver about its axis added to the aim pose [deg]."),
    exact: bool = typer.Option(False, "--exact", help="Full catenary IK per wind direction (slower)."),
    plot: Path | None = typer.Option(None, "--plot", help="Write a PNG: feasible region slices with the year's trajectory."),
    prestress: bool = typer.Option(False, "--prestress", help="Also the prestress capacity of every pose (no wind): the "
                                   "highest floor all cables can be held at (about 2 min for a year at 15 min)."),
    json: bool = typer.Option(False, "--json", help="Machine-readable summary with feasible_fraction."),
) -> None:
    """Wrench feasibility of the year's trajectory (every trackable sun position) under wind from any direction."""
    from cabletrack.cdpr.workspace import year_check

    parsed(parse_duration, step, "--step", maximum_s=31 * 86400.0)  # checked here; year_check keeps the text
    plot = output_file(plot, "--plot", suffixes=(".png",))
    p = load_plant_or_exit(plant)
    _robot_or_exit(p)
    if directions < 3:
        fail(f"--directions must be at least 3, got {directions}")
    if wind is not None and not 0 <= wind <= 80:
        fail(f"--wind must be 0 to 80 m/s, got {wind}")
    from .progress import spinner

    try:
        with spinner(f"wrench feasibility of {year}'s aim poses at {step} steps, {directions} wind directions",
                     enabled=not json):
            y = year_check(p, step=step.strip(), year=year, n_directions=directions, wind_speed_m_s=wind,
                           spin_offset_rad=np.radians(spin_deg), exact=exact)
    except ValueError as err:
        fail(str(err))
    if not y["n_poses"]:
        fail(f"no trackable sun position in {year} at {step} steps (the steps fall at night?): nothing to check; "
             "give a step of minutes or hours, such as 15min", FAILED, key="--step", value=step,
             expected="a step that samples the day, such as 15min")
    r = y["result"]
    bad = np.where(~r.feasible)[0]
    times = y["times"]
    summary = {"plant": p.name, "feasible_fraction": y["feasible_fraction"], "n_poses": y["n_poses"],
               "n_infeasible": y["n_infeasible"], "settings": y["settings"],
               "tension_max_n": float(r.tension_max_n.max()) if len(bad) < len(times) else None,
               "length_range_m": [float(r.length_min_m.min()), float(r.length_max_m.max())] if y["n_poses"] else None,
               "cable_length_limits_m": [p.cable.length_min_m, p.cable.length_max_m],
               "tension_limits_n": [p.cable.tension_min_n, p.cable.tension_max_n],
               "failures": [{"time": times[i].isoformat(), "center_m": y["T_W_R"][i, :3, 3], "reason": r.reason[i]}
                            for i in bad[:50]]}
    if prestress and y["n_poses"]:
        summary["prestress"] = _prestress_summary(p, times, y["T_W_R"])
    if plot is not None:
        from cabletrack.cdpr.workspace import workspace_maps
        from cabletrack.report.workspace_plot import plot_workspace
        from cabletrack.sun import solar_position

        maps = workspace_maps(p, n_directions=min(directions, 8))
        sp = solar_position(times, p.site)
        azel = np.stack([sp["azimuth_deg"].to_numpy(), sp["elevation_deg"].to_numpy()], -1)
        plot_workspace(p, maps, y["T_W_R"], r.feasible, plot, sun_az_el_deg=azel,
                       title=f"{p.name}: wrench-feasible workspace, wind {y['settings']['wind_speed_m_s']} m/s from "
                             f"{directions} directions; year {year} feasible fraction {y['feasible_fraction']:.4f}")
        summary["plot"] = str(plot)
    if json:
        print_json(summary)
        return
    console.print(f"{p.name}: {y['n_poses']} trackable sun positions of {year} at {step} steps, wind "
                  f"{y['settings']['wind_speed_m_s']} m/s from {directions} directions")
    console.print(f"feasible fraction {y['feasible_fraction']:.4f} ({y['n_infeasible']} infeasible)")
    if summary["length_range_m"]:
        console.print(f"cable lengths {summary['length_range_m'][0]:.2f} to {summary['length_range_m'][1]:.2f} m "
                      f"(limits {p.cable.length_min_m} to {p.cable.length_max_m}); largest tension "
                      f"{summary['tension_max_n']:.0f} N (limit {p.cable.tension_max_n:.0f})")
    for f in summary["failures"][:10]:
        console.print(f"  {f['time']}: {f['reason']}")
    if "prestress" in summary:
        ps = summary["prestress"]
        console.print(f"prestress capacity (highest floor for every cable, no wind, +-{ps['resolution_n']:.0f} N): "
                      f"min {ps['min_n']:.0f} N, p5 {ps['p5_n']:.0f} N, median {ps['median_n']:.0f} N")
        for w in ps["lowest"][:5]:
            console.print(f"  {w['time']}: {w['capacity_n']:.0f} N")
    if plot is not None:
        console.print(f"plot: {plot}")


def _prestress_summary(p, times, T_W_R) -> dict:
    """Prestress capacity over the poses: min, p5, median, and the lowest local times."""
    from cabletrack.cdpr.workspace import prestress_capacity

    from .progress import spinner

    with spinner(f"prestress capacity of {len(T_W_R)} poses", enabled=not _json_requested()):
        r = prestress_capacity(p, T_W_R)
    cap = r.capacity_n
    ok = np.isfinite(cap)
    order = np.argsort(np.where(ok, cap, -np.inf))
    local = times.tz_convert(p.site.timezone)
    lowest, seen = [], set()
    for i in order:  # the lowest pose of each of the worst days
        day = local[i].date()
        if day in seen:
            continue
        seen.add(day)
        lowest.append({"time": local[i].isoformat(), "capacity_n": float(cap[i]) if ok[i] else None})
        if len(lowest) == 10:
            break
    c = cap[ok]
    return {"min_n": float(c.min()) if len(c) else None, "p5_n": float(np.percentile(c, 5)) if len(c) else None,
            "median_n": float(np.median(c)) if len(c) else None, "n_below_tension_min": int((~ok).sum()),
            "resolution_n": r.resolution_n, "lowest": lowest}


CHAIN_TIMES = ("2026-06-21T08:00+00:00", "2026-06-21T13:30+00:00", "2026-06-21T17:30+00:00",
               "2026-12-21T09:30+00:00", "2026-12-21T12:30+00:00", "2026-12-21T14:30+00:00",
               "2026-03-20T08:00+00:00", "2026-03-20T16:00+00:00")


@app.command("chain")
def chain_cmd(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file."),
    times: list[str] | None = typer.Option(None, "--time", help="ISO-8601 time with offset, repeatable: the aim pose "
                                           "for the sun then (default 8 times of June 21, December 21 and March 20)."),
    pulley_loss: float = typer.Option(0.02, "--pulley-loss", help="Tension lost over a pulley, a fraction (0.02: a "
                                      "rolling-bearing sheave's efficiency 0.98)."),
    pose_errors: bool = typer.Option(True, "--pose-errors/--no-pose-errors", help="Also the receiver's position error "
                                     "of leaving each element out (the true plant's FK; about 0.3 s a pose)."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output, per pose and cable [mm]."),
) -> None:
    """What each element of the chain (stretch, sag, towers, lead rope, drum layering, gearbox torsion, pulley
    friction) changes in the cable lengths at aim poses, and how far the receiver goes if it is left out."""
    from cabletrack.cdpr.chain import ELEMENTS, chain_effects

    p = load_plant_or_exit(plant)
    _robot_or_exit(p)
    if not 0 <= pulley_loss < 0.5:
        fail(f"--pulley-loss must be a fraction in [0, 0.5), got {pulley_loss}", key="--pulley-loss",
             value=pulley_loss, expected="a fraction in [0, 0.5)")
    times = list(times or CHAIN_TIMES)
    T = np.array([_aim_pose(p, t) for t in times])
    c = chain_effects(p, T, pulley_loss=pulley_loss, pose_errors=pose_errors)
    mm = lambda x: np.round(1e3 * np.asarray(x, float), 2)  # noqa: E731
    poses = []
    for i, t in enumerate(times):
        poses.append({"time": t, "centre_m": T[i, :3, 3], "axis": T[i, :3, 2], "feasible": bool(c.feasible[i]),
                      "reason": str(c.reason[i]), "tensions_n": np.round(c.tensions[i], 1),
                      "tension_exit_n": np.round(c.tension_exit[i], 1),
                      "exit_displacement_mm": mm(c.exit_displacement_m[i]),
                      "dL_mm": {k: mm(c.dL[k][i]) for k in ELEMENTS},
                      "pose_error_mm": {k: float(mm(c.pose_error_m[k][i])) for k in ELEMENTS}})
    notes = dict(c.notes, lead_lengths_m=np.asarray(c.notes["lead_lengths_m"]).tolist())
    out = {"plant": p.name, "cables": list(c.names), "elements": list(ELEMENTS), "home_lengths_m": c.home_lengths_m,
           "notes": notes, "poses": poses}
    if json:
        print_json(out)
        return
    tab = Table(title=escape(f"{p.name}: largest change in a cable's unstretched length by element [mm] "
                             f"(the receiver's position error if the element is left out [mm])"), box=box.SIMPLE_HEAD)
    for col in ("time UTC", "centre [m]", "T [kN]") + ELEMENTS:
        tab.add_column(escape(col), justify="right", no_wrap=True)
    for i, q in enumerate(poses):
        cells = []
        for k in ELEMENTS:
            d, e = q["dL_mm"][k], q["pose_error_mm"][k]
            cells.append(f"{d[np.argmax(np.abs(d))]:+.1f}" + ("" if np.isnan(e) else f" ({e:.0f})"))
        tab.add_row(q["time"][5:16].replace("T", " "), ",".join(f"{x:.1f}" for x in T[i, :3, 3]),
                    f"{c.tensions[i].min() / 1e3:.1f}-{c.tensions[i].max() / 1e3:.1f}", *cells)
    console.print(tab)
    console.print(f"towers: {', '.join(notes['compliant_towers']) or 'all rigid (no structure in the plant)'}; drum "
                  f"{'layered' if notes['drum_layered'] else 'ideal'}; lead ropes {notes['lead_lengths_m']} m (winch at the "
                  f"tower's foot); pulley loss {pulley_loss:.1%}; winches homed at the stow pose; no wind")


# --prior's keys: the Prior field each sets and the factor from the key's unit to the field's
_PRIOR_KEYS = {"exit_mm": ("exit_m", 1e-3), "ea_percent": ("ea", 1e-2), "mass_percent": ("mass", 1e-2),
               "offset_mm": ("offset_m", 1e-3), "drum_percent": ("drum", 1e-2), "tower_percent": ("tower", 1e-2)}


def _prior_or_exit(text: str | None):
    """--prior "ea_percent=3,tower_percent=10" as a cdpr.identify.Prior (the rest at its defaults)."""
    from cabletrack.cdpr.identify import Prior

    if text is None:
        return Prior()
    expected = ", ".join(_PRIOR_KEYS)
    fields = {}
    for item in (x.strip() for x in text.split(",") if x.strip()):
        key, eq, value = item.partition("=")
        key = key.strip()
        if key not in _PRIOR_KEYS or not eq:
            fail(f"--prior {item!r}: expected KEY=VALUE with KEY one of {expected}", key="--prior", value=text,
                 expected=f"KEY=VALUE, KEY in {expected}")
        try:
            v = float(value)
        except ValueError:
            v = float("nan")
        if not (np.isfinite(v) and v > 0):
            fail(f"--prior {key}={value.strip()}: expected a standard deviation > 0", key="--prior", value=text,
                 expected="a number > 0")
        field_name, unit = _PRIOR_KEYS[key]
        fields[field_name] = v * unit
    return Prior(**fields)


@app.command("identify")
def identify_cmd(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file: the nominal plant."),
    samples: Path | None = typer.Option(None, "--samples", help="Samples file (JSON Lines: measured poses, drum "
                                        "lengths, tensions; docs/cdpr.md)."),
    simulation: Path | None = typer.Option(None, "--simulation", help="Instead of --samples: a `simulate --out` "
                                           "folder; its measured poses, commanded lengths and load cells, and on "
                                           "the twin the true values to compare with."),
    every: int = typer.Option(1, "--every", help="With --simulation: every n-th usable step."),
    max_samples: int = typer.Option(400, "--max-samples", help="With --simulation: at most this many samples of "
                                    "the day's tracking, spread over it."),
    max_calibration_samples: int = typer.Option(200, "--max-calibration-samples", help="With --simulation: at most "
                                                "this many of its calibration sweep (simulate --calibration)."),
    camera_errors: bool = typer.Option(True, "--camera-errors/--no-camera-errors", help="Estimate the camera "
                                       "network's calibration errors with the robot (6 per camera, through the pose "
                                       "solve's sensitivity at each pose): they bias every measured pose, by an "
                                       "amount that changes with the pose."),
    camera_rotation_mrad: float = typer.Option(0.1, "--camera-rotation-sigma-mrad", help="Their prior: each camera's "
                                               "calibrated orientation's uncertainty per axis [mrad] (the twin's 0.1)."),
    camera_position_mm: float = typer.Option(3.0, "--camera-position-sigma-mm", help="Their prior: each camera's "
                                             "calibrated centre's uncertainty per axis [mm] (the twin's 3)."),
    write_samples: Path | None = typer.Option(None, "--write-samples", help="With --simulation: also write the "
                                              "samples used as a samples file."),
    kinematics: str | None = typer.Option(None, "--kinematics", help="Cable model: catenary or straight (default: "
                                          "catenary, or the simulation's)."),
    towers: str | None = typer.Option(None, "--towers", help="rigid or compliant (a stiffness per tower with a "
                                      "structure); default: compliant where the plant has structures, or the "
                                      "simulation's true towers."),
    prior: str | None = typer.Option(None, "--prior", help="The robot's prior sigmas where you know better than the "
                                     "build tolerances (a rope certificate's EA, a tower's load test), comma-"
                                     "separated KEY=VALUE, KEY one of " + ", ".join(_PRIOR_KEYS) + "; e.g. "
                                     "ea_percent=3,tower_percent=10. The others keep the build tolerances (the "
                                     "table's prior sigma column)."),
    output: Path | None = typer.Option(None, "-o", "--output", help="Write the result as JSON (.json)."),
    plot: Path | None = typer.Option(None, "--plot", help="Draw the estimates with their sigmas against the prior "
                                     "(and the twin's truth with --simulation) as a PNG (.png)."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Self-calibration: the exit points, each cable's EA, rope mass, length offset and drum radius, and the
    towers' stiffness, by least squares on measured poses, drum lengths and tensions, with their sigmas and
    the combinations the data cannot tell apart."""
    from cabletrack.cdpr.identification_file import identification_record
    from cabletrack.cdpr.identify import identify
    from cabletrack.exchange.identification_samples import read_samples
    from cabletrack.pose.sensitivity import camera_pose_errors
    from cabletrack.exchange.identification_samples import write_samples as write_samples_file

    p = load_plant_or_exit(plant)
    _robot_or_exit(p)
    if (samples is None) == (simulation is None):
        fail("give one of --samples FILE or --simulation DIR")
    for key, v in (("--camera-rotation-sigma-mrad", camera_rotation_mrad), ("--camera-position-sigma-mm", camera_position_mm)):
        if not (np.isfinite(v) and v > 0):
            fail(f"{key} {v:g}: expected a standard deviation > 0", key=key, value=v, expected="a number > 0")
    cam_rot, cam_pos = 1e-3 * camera_rotation_mrad, 1e-3 * camera_position_mm
    robot_prior = _prior_or_exit(prior)
    out_path = output_file(output, "--output", suffixes=(".json",)) if output is not None else None
    plot_path = output_file(plot, "--plot", suffixes=(".png",)) if plot is not None else None
    cables = [c.name for c in p.cables]
    truth, source = None, {}
    if simulation is not None:
        from cabletrack.sim.identification import run_models, samples_from_run, true_parameters
        from cabletrack.sim.run_folder import RunFolderError, read_run

        try:
            run = read_run(simulation)
            settings, arrays = run.settings, run.closed
        except RunFolderError as err:
            fail(f"--simulation: {err}")
        if settings.get("plant") != p.name:
            fail(f"--simulation {simulation} is a run of {settings.get('plant')!r}, not of {p.name!r}")
        try:
            s, idx = samples_from_run(p, arrays, settings, every=every, max_samples=max_samples,
                                      max_calibration_samples=max_calibration_samples)
        except ValueError as err:
            fail(f"--simulation {simulation}: {err}")
        kin_run, towers_run, _ = run_models(settings)
        kinematics = kinematics or kin_run
        towers = towers or towers_run
        times = arrays["times_utc"]
        truth, _ = true_parameters(p, settings, times, camera_errors=camera_errors)
        source = {"simulation": str(simulation), "seed": settings["seed"], "steps": idx.tolist()}
        if write_samples is not None:
            write_samples_file(output_file(write_samples, "--write-samples"), s, cables, times[idx])
    else:
        try:
            s, _ = read_samples(samples, cables)
        except (OSError, ValueError) as err:
            fail(f"--samples {samples}: {err}")
        source = {"samples": str(samples)}
    kinematics = kinematics or "catenary"
    towers = towers or ("compliant" if any(t.structure is not None for t in p.towers) else "rigid")
    if kinematics not in ("catenary", "straight"):
        fail(f"--kinematics must be catenary or straight, got {kinematics!r}")
    if towers not in ("rigid", "compliant"):
        fail(f"--towers must be rigid or compliant, got {towers!r}")
    try:
        errors = camera_pose_errors(p, s.T_W_R, rotation_rad=cam_rot, position_m=cam_pos) if camera_errors else None
        r = identify(p, s, kinematics=kinematics, towers=towers, pose_errors=errors, prior=robot_prior)
    except ValueError as err:
        fail(str(err))
    if truth is not None and len(truth) != len(r.estimate):
        truth = np.concatenate([truth, np.zeros(len(r.estimate) - len(truth))])[:len(r.estimate)]
    result = {"source": source, **identification_record(p, r, kinematics, towers)}
    rows = result["parameters"]
    if truth is not None:
        for j, row in enumerate(rows):
            known = bool(np.isfinite(truth[j]))
            row["true"] = float(truth[j]) if known else None
            row["error_sigmas"] = float((r.estimate[j] - truth[j]) / r.sigma[j]) if r.sigma[j] > 0 and known else None
    m = len(cables)
    if truth is not None:
        e = (r.estimate - truth)[:7 * m].reshape(m, 7)
        result["errors_vs_true"] = {
            "exit_max_mm": float(1e3 * np.abs(e[:, :3]).max()), "exit_norm_max_mm": float(1e3 * np.linalg.norm(e[:, :3], axis=1).max()),
            "ea_max_percent": float(100 * np.abs(e[:, 3]).max()),
            "tower_max_percent": (float(100 * np.abs((r.estimate - truth)[r.indices("tower[")]).max())
                                  if len(r.indices("tower[")) else None),
            "offset_max_mm": float(1e3 * np.abs(e[:, 5]).max()),
            "max_abs_error_sigmas": float(np.nanmax(np.abs([q["error_sigmas"] for q in rows
                                                            if q["error_sigmas"] is not None])))}
    if out_path is not None:
        from cabletrack.exchange.atomic import atomic_path
        from cabletrack.exchange.provenance import versions

        import json as _json

        from .common import _jsonable

        result["versions"] = versions()
        with atomic_path(out_path) as tmp:
            tmp.write_text(_json.dumps(_jsonable(result), indent=1) + "\n")
    if plot_path is not None:
        from cabletrack.report.identification_plot import plot_identification

        plot_identification(result, plot_path)
    if json:
        print_json(result)
        return
    tab = Table(title=escape(f"{p.name}: identified parameters ({r.info['n_samples']} samples, {kinematics}, towers "
                             f"{towers}; chi2/dof {r.info['chi2_per_dof']:.2f}, rms {r.info['rms_mm']:.2f} mm)"),
                box=box.SIMPLE_HEAD)
    cols = ["parameter", "unit", "estimate", "sigma", "prior sigma"] + (["true", "error [sigma]"] if truth is not None else [])
    for col in cols:
        tab.add_column(escape(col), justify="right", no_wrap=True)
    for q in rows:
        k = 1e3 if q["unit"] == "m" else 1e2
        u = "mm" if q["unit"] == "m" else "%"
        cells = [escape(q["name"]), u, f"{k * q['estimate']:+.2f}", f"{k * q['sigma']:.2f}", f"{k * q['prior_sigma']:.2f}"]
        if truth is not None:
            cells += ["" if q["true"] is None else f"{k * q['true']:+.2f}",
                      "" if q["error_sigmas"] is None else f"{q['error_sigmas']:+.1f}"]
        tab.add_row(*cells)
    console.print(tab)
    for w in r.weak:
        console.print(escape(f"weak (singular value {w['singular_value']:.2f}): "
                             + ", ".join(f"{v:+.2f} {k}" for k, v in w["parameters"].items())))
    if truth is not None:
        console.print(escape(f"errors vs the twin's truth: {result['errors_vs_true']}"))


@app.command("calibration-trajectory")
def calibration_trajectory_cmd(
    plant: str = typer.Option(..., "--plant", help="Preset or TOML file: the nominal plant."),
    output: Path = typer.Option(..., "-o", "--output", help="Write the poses here (.json; simulate --calibration reads it)."),
    poses: int = typer.Option(12, "--poses", help="How many poses the sweep visits."),
    hold: str = typer.Option("5min", "--hold", help="Time at each pose, the slew to it included: 5min, 300s."),
    candidates: str = typer.Option("2026-03-20,2026-09-22,2026-12-21", "--candidates",
                                   help="Days (YYYY-MM-DD, comma-separated) whose aim poses are the candidates."),
    every: str = typer.Option("30min", "--every", help="Candidate aim poses at this step of each day."),
    day: str | None = typer.Option(None, "--day", help="The day of tracking the sweep adds to (YYYY-MM-DD): its aim "
                                   "poses count as already measured, so the sweep picks what the day lacks."),
    excite: float = typer.Option(2000.0, "--excite-tensions", help="The tension excitation's amplitude held at each "
                                 "pose [N] (as simulate --excite-tensions; 0: none)."),
    json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """A calibration sweep for the robot's self-calibration (before sunrise: the cameras see the LEDs at
    night): the candidate aim poses of other days that tell the identification most (D-optimal design,
    greedy), in visiting order, written for `simulate --calibration`."""
    import pandas as pd

    from cabletrack.cdpr.identify import design_calibration, excitation_samples
    from cabletrack.pose.sensitivity import camera_pose_errors
    from cabletrack.control.nominal import home_lengths, nominal_model
    from cabletrack.control.safety import stow_pose
    from cabletrack.exchange.calibration_trajectory import write_trajectory
    from cabletrack.exchange.provenance import versions
    from cabletrack.optics import trajectory
    from cabletrack.sun import day_times

    p = load_plant_or_exit(plant)
    _robot_or_exit(p)
    out_path = output_file(output, "--output", suffixes=(".json",))
    if poses < 1:
        fail(f"--poses must be >= 1, got {poses}", key="--poses", value=poses, expected="a count >= 1")
    hold_s = parsed(parse_duration, hold, "--hold", minimum_s=1.0, maximum_s=3600.0).total_seconds()
    step = parsed(parse_duration, every, "--every", minimum_s=60.0, maximum_s=86400.0)
    if not (np.isfinite(excite) and 0 <= excite <= 0.5 * (p.cable.tension_max_n - p.cable.tension_min_n)):
        fail(f"--excite-tensions {excite:g}: expected 0 to {0.5 * (p.cable.tension_max_n - p.cable.tension_min_n):.0f} N "
             "(half the cables' tension range)", key="--excite-tensions", value=excite, expected="a tension [N]")
    days = [d.strip() for d in candidates.split(",") if d.strip()]
    import datetime

    for d in days + ([day] if day else []):
        try:
            datetime.date.fromisoformat(d)
        except ValueError:
            fail(f"not a date: {d!r}", key="--candidates" if d != day else "--day", value=d, expected="YYYY-MM-DD")
    if not days:
        fail("--candidates: give at least one day", key="--candidates", value=candidates, expected="YYYY-MM-DD,...")
    towers = "compliant" if any(t.structure is not None for t in p.towers) else "rigid"
    model = nominal_model(p, "catenary", towers=towers)
    Ts, src = [], []
    for d in days:
        t, a = trajectory(p, day_times(d, p.site.timezone, step), trackable_only=True)
        Ts += list(a.T_W_R)
        src += [x.isoformat() for x in t]
    if not Ts:
        fail(f"no trackable aim pose on {', '.join(days)}", key="--candidates", value=candidates)
    base = None
    home = home_lengths(p, "catenary", towers=towers)  # the winches are homed at the stow pose
    if day:
        t, a = trajectory(p, day_times(day, p.site.timezone, step), trackable_only=True)
        if len(t):
            base, _ = excitation_samples(model, a.T_W_R, amplitude_n=excite, home_lengths_m=home)
    try:
        des = design_calibration(p, model, np.array(Ts), poses, base=base, amplitude_n=excite, towers=towers,
                                 start_T_W_R=stow_pose(p), home_lengths_m=home,
                                 pose_error_model=lambda T: camera_pose_errors(p, T))  # as cdpr identify's fit
    except ValueError as err:
        fail(str(err))
    sources = [src[i] for i in des.index]
    settings = {"candidates": days, "every": every, "day": day, "excite_tensions_n": excite, "towers": towers,
                "kinematics": "catenary", "total_gain_nat": des.total_nat, "versions": versions()}
    write_trajectory(out_path, p.name, des.T_W_R, hold_s, gains=des.gain_nat, sources=sources, extra={"settings": settings})
    rows = [{"position_m": T[:3, 3], "axis": T[:3, 2], "gain_nat": g, "source": s_}
            for T, g, s_ in zip(des.T_W_R, des.gain_nat, sources)]
    if json:
        print_json({"output": str(out_path), "hold_s": hold_s, "total_gain_nat": des.total_nat, "poses": rows})
        return
    tab = Table(title=escape(f"{p.name}: calibration sweep, {len(rows)} poses of {des.info['candidates']} candidates, "
                             f"{hold_s:.0f} s each ({len(rows) * hold_s / 60:.0f} min); adds {des.total_nat:.1f} nat"),
                box=box.SIMPLE_HEAD)
    for col in ("#", "centre [m]", "axis", "gain [nat]", "from the aim pose of"):
        tab.add_column(escape(col), justify="right", no_wrap=True)
    for i, r in enumerate(rows):
        tab.add_row(str(i + 1), "[" + ", ".join(f"{v:.2f}" for v in r["position_m"]) + "]",
                    "[" + ", ".join(f"{v:+.2f}" for v in r["axis"]) + "]", f"{r['gain_nat']:.2f}", escape(r["source"]))
    console.print(tab)
    console.print(escape(f"written: {out_path}"))

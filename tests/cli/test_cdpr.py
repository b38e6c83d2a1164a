"""`cabletrack cdpr ik|fk|workspace` end to end."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cabletrack.cdpr import inverse_kinematics
from cabletrack.cli.main import app

runner = CliRunner()


def test_ik_then_fk_round_trip_json(mosaic):
    r = runner.invoke(app, ["cdpr", "ik", "--plant", "mosaic-30m", "--pose-deg", "1,3,9,5.7296,-11.4592,0", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["feasible"] and d["residual_n"] < 1e-6
    L = [c["unstretched_length_m"] for c in d["cables"]]
    lib = inverse_kinematics(mosaic, np.array(d["pose"]["T_W_R"]))
    assert np.allclose(L, lib.unstretched_lengths, rtol=1e-12)
    r = runner.invoke(app, ["cdpr", "fk", "--plant", "mosaic-30m", "--lengths", ",".join(map(repr, L)),
                            "--prior-deg", "1.1,2.9,9.1,5.7296,-11.4592,0", "--json"])
    assert r.exit_code == 0, r.output
    f = json.loads(r.stdout)
    assert f["converged"] and np.allclose(f["pose"]["position_m"], [1, 3, 9], atol=1e-6)


def test_ik_shapes_end_at_exit_and_attachment():
    r = runner.invoke(app, ["cdpr", "ik", "--plant", "mosaic-30m", "--pose-deg", "0,3,9,0,0,0", "--json",
                            "--shape-points", "5"])
    assert r.exit_code == 0, r.output
    for c in json.loads(r.stdout)["cables"]:
        s = np.array(c["shape_m"])
        assert s.shape == (5, 3) and np.allclose(s[0], c["exit_point_m"], atol=1e-9)
        # the middle of a sagging cable lies below its chord
        assert s[2, 2] < 0.5 * (s[0, 2] + s[-1, 2])


def test_ik_time_and_bad_input():
    r = runner.invoke(app, ["cdpr", "ik", "--plant", "mosaic-30m", "--time", "2026-06-21T12:00:00+02:00"])
    assert r.exit_code == 0 and "feasible" in r.output
    r = runner.invoke(app, ["cdpr", "ik", "--plant", "mosaic-30m", "--pose-deg", "1,2"])
    assert r.exit_code != 0 and "6 finite" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["cdpr", "ik", "--plant", "mosaic-30m", "--time", "2026-06-21T23:00:00+02:00"])
    assert r.exit_code != 0 and "not trackable" in r.output


def test_workspace_json():
    r = runner.invoke(app, ["cdpr", "workspace", "--plant", "mosaic-30m", "--step", "53h", "--directions", "4",
                            "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["feasible_fraction"] == 1.0 and d["n_poses"] > 20
    assert d["length_range_m"][1] <= 35.0


def test_fk_against_the_plants_limits(mosaic):
    """Lengths the winches cannot pay out are refused before the solve; an equilibrium that needs
    tensions above the rope's safe working load is not a state of the plant (exit 1, problems named)."""
    lo, hi = mosaic.cable.length_min_m, mosaic.cable.length_max_m
    for v in (0.5 * lo, 2 * hi):
        r = runner.invoke(app, ["cdpr", "fk", "--plant", "mosaic-30m", "--lengths", ",".join([str(v)] * 8), "--json"])
        err = json.loads(r.stdout)["error"]
        assert r.exit_code == 2 and err["key"] == "--lengths" and f"[{lo:g}, {hi:g}] m" in err["expected"]
    # too short for the span: the statics give tensions far above the limit (checked against the library)
    L = "23.377,19.808,23.377,19.808,23.377,19.808,23.377,19.808"
    r = runner.invoke(app, ["cdpr", "fk", "--plant", "mosaic-30m", "--lengths", L, "--json"])
    d = json.loads(r.stdout)
    assert r.exit_code == 1 and d["converged"] and not d["plausible"]
    worst = max(max(c["tension_attachment_n"], c["tension_exit_n"]) for c in d["cables"])
    assert worst > mosaic.cable.tension_max_n and "safe working load" in d["problems"][0]
    # the IK lengths of a real aim pose: plausible, no problems
    ik = json.loads(runner.invoke(app, ["cdpr", "ik", "--plant", "mosaic-30m", "--time", "2026-06-21T12:00:00+02:00",
                                        "--json"]).stdout)
    L = ",".join(repr(c["unstretched_length_m"]) for c in ik["cables"])
    r = runner.invoke(app, ["cdpr", "fk", "--plant", "mosaic-30m", "--lengths", L, "--json"])
    d = json.loads(r.stdout)
    assert r.exit_code == 0 and d["plausible"] and d["problems"] == [] and d["warnings"] == []


def test_chain_table_json(mosaic):
    from cabletrack.cdpr.chain import chain_effects

    t = "2026-06-21T13:30+00:00"
    r = runner.invoke(app, ["cdpr", "chain", "--plant", "mosaic-30m", "--time", t, "--no-pose-errors", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    q = d["poses"][0]
    assert q["time"] == t and set(q["dL_mm"]) == set(d["elements"])
    lib = chain_effects(mosaic, _aim(mosaic, t), pose_errors=False)
    assert np.allclose(q["dL_mm"]["towers"], np.round(1e3 * lib.dL["towers"][0], 2))
    r = runner.invoke(app, ["cdpr", "chain", "--plant", "mosaic-30m", "--time", t, "--no-pose-errors"])
    assert r.exit_code == 0 and "towers" in r.output and "[mm]" in r.output


def _aim(plant, t):
    import pandas as pd

    from cabletrack.optics import trajectory

    return trajectory(plant, pd.DatetimeIndex([t]), trackable_only=False)[1].T_W_R[0]


def test_chain_bad_inputs():
    r = runner.invoke(app, ["cdpr", "chain", "--plant", "mosaic-30m", "--pulley-loss", "0.7"])
    assert r.exit_code != 0 and "--pulley-loss" in r.output
    r = runner.invoke(app, ["cdpr", "chain", "--plant", "lab-1to15"])
    assert r.exit_code != 0 and "no cables" in r.output


def test_identify_from_a_samples_file(tmp_path, mosaic):
    """cdpr identify on a samples file of the nominal plant itself (straight cables): every parameter
    near zero, the table's JSON with sigmas and the weak combinations (the ropes' mass: no sag)."""
    from cabletrack.cdpr.identify import Samples
    from cabletrack.control.nominal import nominal_model
    from cabletrack.exchange.identification_samples import write_samples
    from cabletrack.optics import trajectory
    from cabletrack.sun import day_times

    _, a = trajectory(mosaic, day_times("2026-06-21", mosaic.site.timezone, "30min"), trackable_only=True)
    mdl = nominal_model(mosaic, "straight")
    ik = [mdl.ik(t, np.zeros(3)) for t in a.T_W_R]
    home = mdl.ik(np.eye(4), np.zeros(3)).unstretched_lengths
    s = Samples(a.T_W_R, [r.unstretched_lengths for r in ik], [r.tensions for r in ik], home)
    f = write_samples(tmp_path / "s.jsonl", s, [c.name for c in mosaic.cables])
    r = runner.invoke(app, ["cdpr", "identify", "--plant", "mosaic-30m", "--samples", str(f), "--kinematics",
                            "straight", "--towers", "rigid", "--json", "-o", str(tmp_path / "id.json"),
                            "--plot", str(tmp_path / "id.png")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "id.png").read_bytes()[:4] == b"\x89PNG"
    d = json.loads(r.output)
    nc = len(mosaic.cameras)
    assert len(d["parameters"]) == 56 + 6 * nc  # with the cameras' errors (--camera-errors, the default)
    assert [q["name"] for q in d["parameters"][-6:]] == [f"cam_{k}[{mosaic.cameras[-1].name}]"
                                                          for k in ("rx", "ry", "rz", "x", "y", "z")]
    assert d["parameters"][-1]["prior_sigma"] == 0.003
    assert max(abs(q["estimate"]) for q in d["parameters"]) < 1e-6
    assert {k for w in d["weak_combinations"] for k in w["parameters"]} >= {f"mass[{c.name}]" for c in mosaic.cables}
    assert json.loads((tmp_path / "id.json").read_text())["info"]["n_samples"] == len(a.T_W_R)
    r = runner.invoke(app, ["cdpr", "identify", "--plant", "mosaic-30m"])
    assert r.exit_code != 0 and "--samples" in r.output
    r = runner.invoke(app, ["cdpr", "identify", "--plant", "mosaic-30m", "--samples", str(f),
                            "--camera-position-sigma-mm", "0"])
    assert r.exit_code != 0 and "--camera-position-sigma-mm" in r.output and "> 0" in r.output
    r = runner.invoke(app, ["cdpr", "identify", "--plant", "mosaic-30m", "--samples", str(f), "--kinematics",
                            "straight", "--towers", "rigid", "--no-camera-errors", "--json"])
    assert r.exit_code == 0 and len(json.loads(r.output)["parameters"]) == 56
    # a tighter prior where the user knows better (a rope certificate): those rows carry it, the data can
    # only narrow it, and the rest keep the build tolerances
    r = runner.invoke(app, ["cdpr", "identify", "--plant", "mosaic-30m", "--samples", str(f), "--kinematics",
                            "straight", "--towers", "rigid", "--no-camera-errors", "--json", "--prior",
                            "ea_percent=3, exit_mm=20"])
    assert r.exit_code == 0, r.output
    q = {x["name"]: x for x in json.loads(r.output)["parameters"]}
    c = mosaic.cables[0].name
    assert q[f"ea[{c}]"]["prior_sigma"] == pytest.approx(0.03) and q[f"exit_x[{c}]"]["prior_sigma"] == pytest.approx(0.02)
    assert q[f"drum[{c}]"]["prior_sigma"] == pytest.approx(0.005)  # Prior()'s
    assert all(x["sigma"] <= x["prior_sigma"] * (1 + 1e-9) for x in q.values())
    for bad, says in (("ea=3", "ea_percent"), ("ea_percent=-1", "> 0"), ("ea_percent=x", "> 0"), ("ea_percent", "KEY=VALUE")):
        r = runner.invoke(app, ["cdpr", "identify", "--plant", "mosaic-30m", "--samples", str(f), "--prior", bad])
        assert r.exit_code == 2 and "--prior" in r.output and says in r.output, (bad, r.output)


def test_identify_from_a_simulation(tmp_path, mosaic):
    """cdpr identify --simulation DIR: the twin's true values beside the estimates (the cameras' true
    calibration errors too), a samples file written."""
    out = tmp_path / "day"
    r = runner.invoke(app, ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--start", "11:00",
                            "--hours", "0.03", "--kinematics", "straight", "--towers", "compliant", "--out", str(out),
                            "--json"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["cdpr", "identify", "--plant", "mosaic-30m", "--simulation", str(out), "--json",
                            "--write-samples", str(tmp_path / "s.jsonl")])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["kinematics"] == "straight" and d["towers"] == "compliant"
    assert all("true" in q for q in d["parameters"]) and len(d["parameters"]) == 60 + 6 * len(mosaic.cameras)
    cam = [q for q in d["parameters"] if q["name"].startswith("cam_x[")]
    assert all(q["true"] is not None and 0 < abs(q["true"]) < 0.02 for q in cam)  # the twin's, drawn at 3 mm
    assert d["errors_vs_true"]["max_abs_error_sigmas"] < 5
    assert (tmp_path / "s.jsonl").read_text().startswith('{"kind": "cdpr-identify-samples"')


def test_calibration_trajectory_then_simulate(tmp_path):
    """`cdpr calibration-trajectory` writes a sweep of the asked size whose poses are candidate aim poses
    (gains > 0), `simulate --calibration` runs it before the window; bad input is refused cleanly."""
    out = tmp_path / "sweep.json"
    r = runner.invoke(app, ["cdpr", "calibration-trajectory", "--plant", "mosaic-30m", "--candidates", "2026-12-21",
                            "--every", "3h", "--poses", "2", "--hold", "60s", "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    f = json.loads(out.read_text())
    assert f["kind"] == "cdpr-calibration-trajectory" and f["hold_s"] == 60.0 and len(f["poses"]) == 2
    assert all(p["gain_nat"] > 0 and p["source"].startswith("2026-12-21") for p in f["poses"])
    assert d["total_gain_nat"] > 0
    run = tmp_path / "run"
    r = runner.invoke(app, ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--start", "13:00",
                            "--hours", "0.05", "--step", "60s", "--kinematics", "straight", "--calibration", str(out),
                            "--excite-tensions", "1000", "--out", str(run), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads((run / "summary.json").read_text())
    assert s["calibration_steps"] == 2 and s["inputs"]["calibration"]["poses"] == 2
    assert s["inputs"]["excite_tensions"]["amplitude_n"] == 1000.0
    bad = tmp_path / "bad.json"
    bad.write_text('{"kind": "something else"}')
    for args, key in ((["cdpr", "calibration-trajectory", "--plant", "mosaic-30m", "--poses", "0", "-o", str(out)], "--poses"),
                      (["cdpr", "calibration-trajectory", "--plant", "mosaic-30m", "--candidates", "2026-13-01", "-o", str(out)], "--candidates"),
                      (["cdpr", "calibration-trajectory", "--plant", "mosaic-30m", "--excite-tensions", "1e6", "-o", str(out)], "--excite-tensions"),
                      (["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--calibration", str(bad), "--out", str(run)], "--calibration"),
                      (["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--calibration", str(tmp_path / "none.json"), "--out", str(run)], "--calibration"),
                      (["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--excite-tensions", "-5", "--out", str(run)], "--excite-tensions"),
                      (["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--excite-tensions", "1000", "--excite-period", "10", "--out", str(run)], "--excite-period")):
        r = runner.invoke(app, args + ["--json"])
        assert r.exit_code == 2 and "Traceback" not in r.output, (args, r.output)
        assert json.loads(r.stdout)["error"]["key"] == key, (args, r.stdout)

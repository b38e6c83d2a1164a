"""`cabletrack simulate`: the files it writes and its errors."""

import json

import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app
from cabletrack.cli.simulate import parse_step

runner = CliRunner()


def test_parse_step():
    assert parse_step("5s") == 5.0 and parse_step("1min") == 60.0 and parse_step("30s") == 30.0
    for bad in ("fast", "30"):  # a bare number has no unit (it was taken as seconds here, as ns elsewhere)
        with pytest.raises(ValueError, match="--step"):
            parse_step(bad)


def test_simulate_writes_summary_and_report(tmp_path):
    out = tmp_path / "run"
    r = runner.invoke(app, ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--start", "13:00",
                            "--hours", "0.1", "--step", "60s", "--open-loop", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    for key in ("position_error_p95_m", "position_error_max_m", "axis_error_p95_rad", "measurement_error_p95_m",
                "time_within_tolerance_fraction", "steps", "wall_time_s", "open_loop", "settings", "inputs"):
        assert key in s, key
    assert s["steps"] == 7 and s["open_loop"]["steps"] == 7
    # one meaning per key: "events" is the list, "n_events" the count, in both loops
    assert isinstance(s["events"], list) and s["n_events"] == len(s["events"])
    assert isinstance(s["open_loop_events"], list) and s["open_loop"]["n_events"] == len(s["open_loop_events"])
    assert "events" not in s["open_loop"]
    assert s["settings"]["versions"]["numpy"]
    assert (out / "report.html").stat().st_size > 10000
    printed = json.loads(r.stdout)
    assert printed["steps"] == 7


def test_simulate_rejects_a_bad_date_and_a_plant_without_cables(tmp_path):
    r = runner.invoke(app, ["simulate", "--plant", "mosaic-30m", "--date", "21/06/2026", "--out", str(tmp_path)])
    assert r.exit_code != 0 and "Traceback" not in r.output
    r = runner.invoke(app, ["simulate", "--plant", "lab-1to15", "--date", "2026-06-21", "--out", str(tmp_path)])
    assert r.exit_code != 0 and "no cable robot" in r.output


def test_a_window_without_sun_is_refused_before_any_work(tmp_path):
    out = tmp_path / "night"
    r = runner.invoke(app, ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--start", "23:00",
                            "--hours", "1", "--out", str(out), "--json"])
    err = json.loads(r.stdout)["error"]
    assert r.exit_code == 2 and err["key"] == "--start" and "from 08:06 to 20:08" in err["message"]
    assert not out.exists()


@pytest.mark.timeout(300)
def test_ctrl_c_ends_the_whole_command(tmp_path):
    """SIGINT during the closed loop of --open-loop: the closed loop's part is kept, the open loop is
    not started, the exit is 1 with the reason."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    # a short run first: the compiled kernels are in numba's cache, so the long run's loop starts at once
    # (in a fresh clone compiling them takes longer than the sleep below)
    subprocess.run([sys.executable, "-m", "cabletrack", "simulate", "--plant", "mosaic-30m", "--date", "2026-06-21",
                    "--start", "12:00", "--hours", "0.01", "--out", str(tmp_path / "warm"), "--json"],
                   capture_output=True, timeout=150, check=True)
    proc = subprocess.Popen([sys.executable, "-m", "cabletrack", "simulate", "--plant", "mosaic-30m", "--date",
                             "2026-06-21", "--start", "08:30", "--hours", "11", "--step", "1s", "--open-loop",
                             "--out", str(out), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a worker whose SIGINT another test left ignored would hand that on to the child
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while not (out / "summary.json").exists() and not out.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(15.0)  # inside the closed loop: 11 h at 1 s steps is minutes of work (at 5 s, 15 s now)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stderr
    s = json.loads((out / "summary.json").read_text())
    assert "open_loop" not in s and s["open_loop_skipped"].startswith("interrupted")
    assert (out / "arrays_closed.npz").exists() and not (out / "arrays_open.npz").exists()
    assert 0 < s["steps"] < 11 * 3600, s["events"]



def test_an_unfinished_run_never_replaces_a_finished_one(tmp_path):
    out = tmp_path / "run"
    args = ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--start", "13:00", "--hours", "0.05",
            "--step", "60s", "--out", str(out), "--json"]
    assert runner.invoke(app, args).exit_code == 0
    good = (out / "summary.json").read_bytes()
    # a run that fails half way: the finished run stays, the partial one is beside it
    import cabletrack.sim.runner as runner_mod

    real = runner_mod.PoseSensor

    class Failing(real):
        calls = 0

        def measure(self, *a, **k):
            Failing.calls += 1
            if Failing.calls > 2:
                raise RuntimeError("camera network down")
            return super().measure(*a, **k)

    runner_mod.PoseSensor = Failing
    try:
        r = runner.invoke(app, args)
    finally:
        runner_mod.PoseSensor = real
    assert r.exit_code == 1 and "kept" in json.loads(r.stdout)["error"]["message"]
    assert (out / "summary.json").read_bytes() == good
    assert not json.loads((tmp_path / "run.partial" / "summary.json").read_text())["finished"]
    # a finished rerun replaces it and removes the partial folder
    assert runner.invoke(app, args).exit_code == 0
    assert json.loads((out / "summary.json").read_text())["finished"] and not (tmp_path / "run.partial").exists()


def test_simulate_towers_option(tmp_path):
    r = runner.invoke(app, ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--towers", "soft",
                            "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--towers must be rigid or compliant" in r.output
    out = tmp_path / "run"
    r = runner.invoke(app, ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--start", "13:00",
                            "--hours", "0.05", "--step", "60s", "--towers", "compliant", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    assert s["inputs"]["towers"] == {"true": "compliant", "nominal": "compliant"}
    assert s["settings"]["towers"] == {"true": "compliant", "nominal": "compliant"}


def test_simulate_with_an_identified_model(tmp_path):
    """`simulate --model id.json`: the controller starts from the robot in a `cdpr identify -o` file.
    With the twin's own true parameters in it (sim.identification.true_parameters), the open loop of
    the same window lands far nearer than with the plant file's model (what is left is what no
    robot parameter holds: the wind, the cables' heat); a file of another plant is refused naming
    --model."""
    import numpy as np

    from cabletrack.cdpr.identification_file import identification_record
    from cabletrack.cdpr.identify import Identification, parameter_names
    from cabletrack.cli.common import _jsonable
    from cabletrack.plant import load_plant
    from cabletrack.sim.identification import true_parameters
    from cabletrack.sim.run_folder import read_run

    p = load_plant("mosaic-30m")
    base = ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-22", "--start", "11:00", "--hours", "0.5",
            "--step", "30s", "--towers", "compliant", "--open-loop", "--json"]
    r = runner.invoke(app, base + ["--out", str(tmp_path / "nominal")])
    assert r.exit_code == 0, r.output
    run = read_run(tmp_path / "nominal")
    x, _ = true_parameters(p, run.settings, run.closed["times_utc"])
    names, units = parameter_names(p, towers="compliant")
    n = len(names)
    ident = Identification(names, units, x, 1e-8 * np.eye(n), np.full(n, 1e-4), np.ones(n), np.zeros(0), [], {})
    f = tmp_path / "id.json"
    f.write_text(json.dumps(_jsonable(identification_record(p, ident, "catenary", "compliant"))))
    r = runner.invoke(app, base + ["--out", str(tmp_path / "true"), "--model", str(f)])
    assert r.exit_code == 0, r.output
    nominal, true = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("nominal", "true"))
    assert true["inputs"]["controller_model"]["file"] == str(f)
    o_nom, o_true = nominal["open_loop"]["position_error_p95_m"], true["open_loop"]["position_error_p95_m"]
    assert o_nom > 0.015 and o_true < 0.5 * o_nom, (o_nom, o_true)  # measured 21.8 and 7.0 mm
    other = json.loads(f.read_text())
    other["plant"] = "lab-1to15"
    (tmp_path / "other.json").write_text(json.dumps(other))
    r = runner.invoke(app, base + ["--out", str(tmp_path / "x"), "--model", str(tmp_path / "other.json")])
    assert r.exit_code == 2 and "--model" in r.output and "lab-1to15" in r.output, r.output
    assert not (tmp_path / "x").exists()

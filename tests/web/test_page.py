"""The operator's page in a real browser (Debian's Chromium driven by Playwright), inside a network
namespace with only loopback: against a running ``cabletrack run --backend twin`` (fast mode, 12x
real time, so a cycle every 0.42 s), then the same run's telemetry served by ``cabletrack view``.

The page's values are read back and compared with the telemetry database of the same cycle (an
independent reader: ``runtime.telemetry.read_cycles``); a viewer's Stow is refused by the server,
a command without the CSRF token too; an operator's Stow changes the state; an event whose text is
HTML is shown as text; every request the page makes goes to 127.0.0.1. The screenshots go into
docs/images/ (web-live.png, web-recorded.png).
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

import cabletrack
from cabletrack.geometry.transforms import R_from_quat_xyzw
from cabletrack.pose.solve import pose_error
from cabletrack.runtime.telemetry import read_cycles, read_events

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"


def _pose(row, prefix):
    T = np.eye(4)
    T[:3, :3] = R_from_quat_xyzw(np.array([row[f"{prefix}_q{c}"] for c in "xyzw"], float))
    T[:3, 3] = [row[f"{prefix}_{c}_m"] for c in "xyz"]
    return T


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    if not Path(CHROMIUM).exists() or shutil.which("unshare") is None:
        pytest.fail("the browser tests need Debian's chromium and unshare (make sysdeps)")
    work = tmp_path_factory.mktemp("web")
    out = work / "result.json"
    src = str(Path(cabletrack.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    script = " ".join(shlex.quote(str(a)) for a in (sys.executable, Path(__file__).with_name("browser_session.py"),
                                                  work, out, REPO / "docs" / "images"))
    proc = subprocess.Popen(["unshare", "-n", "sh", "-c", f"ip link set lo up && exec {script}"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=280)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0 and out.exists(), err[-4000:]
    return json.loads(out.read_text()), work / "run.db"


@pytest.mark.timeout(320)
def test_live_page_matches_the_telemetry(session):
    res, db = session
    assert not res["errors"], res["errors"]
    df = read_cycles(db).set_index("cycle")
    s = res["shown"]
    row = df.loc[s["cycle"]]
    assert abs(row["time_utc"].timestamp() - s["row_t"]) < 1e-3
    if s["measured_obj"] is not None:  # the 3D view's receiver is the cycle's measured pose
        assert np.allclose(s["measured_obj"], [row[f"measured_{c}_m"] for c in "xyz"], atol=1e-5)
        e = pose_error(_pose(row, "measured"), _pose(row, "target"))
        assert s["pos_text"] == f"{e['position_m'] * 1e3:.2f} mm"
        assert abs(s["plot_pos_mm"] - e["position_m"] * 1e3) < 1e-3
        assert s["axis_text"] == f"{e['axis_rad'] * 1e3:.3f} mrad"
    assert np.allclose(s["target_obj"], [row[f"target_{c}_m"] for c in "xyz"], atol=1e-5)
    assert np.allclose(s["tensions"], row["tensions_n"], atol=0.051)
    assert abs(s["plot_tension_kN"] - row["tensions_n"][0] / 1e3) < 1e-4
    # the cables run from the pulley exits (the plant's) with their sag below the chord
    from cabletrack.plant import load_plant

    plant = load_plant("mosaic-30m")
    pts = np.array(s["cables"][0], float).reshape(-1, 3)
    # from where the rope leaves its swivelling pulley (within a pulley diameter of the exit) ...
    assert np.linalg.norm(pts[0] - plant.exit_points_m[0]) <= 2 * plant.cables[0].pulley_radius_m + 1e-3
    if s["measured_obj"] is not None:  # ... to its attachment on the measured receiver
        T = _pose(row, "measured")
        assert np.allclose(pts[-1], T[:3, :3] @ plant.attachment_points_m[0] + T[:3, 3], atol=2e-3)
    h = np.linalg.norm(pts[:, :2] - pts[0, :2], axis=1)
    chord_z = pts[0, 2] + h / h[-1] * (pts[-1, 2] - pts[0, 2])
    assert (chord_z - pts[:, 2]).max() > 0.05  # a catenary sags (mosaic-30m: some 0.1-0.4 m)
    # it updates (how fast is measured in bench/): the receiver moves, the 3D view redraws, every camera drawn
    assert res["cycle_rate_hz"] > 0 and res["view_rate_hz"] > 0, res
    assert res["renders"] >= 1 and res["moved_m"] != res["first_m"]
    assert all(c[0] >= 1 and c[1] >= 3 and c[2] >= 3 for c in s["cams"].values()), s["cams"]
    assert set(s["cams"]) == {c.name for c in plant.cameras}


@pytest.mark.timeout(320)
def test_commands_need_a_role_and_the_csrf_token(session):
    res, db = session
    assert res["viewer_stow_button_disabled"] and res["viewer_stow"] == 403
    assert res["no_csrf"] == 403
    assert res["cookie_visible_to_js"] == ""  # HttpOnly
    assert res["state_before_stow"] != "STOW"
    assert "stow sent" in res["cmd_msg"] and res["state_after_stow"] == "STOW" and res["stow_event_on_page"]
    ev = read_events(db)
    cmds = ev[ev["kind"] == "command"]
    assert list(cmds["reason"]) == ["stow by olga via web"]  # the viewer's and the token-less ones never arrived
    after = ev[ev.index > cmds.index[0]]
    assert ((after["kind"] == "transition") & (after["to_state"] == "STOW")).any()
    assert res["run_exit"] == 0


@pytest.mark.timeout(320)
def test_recorded_page_escapes_and_stays_local(session):
    res, db = session
    r = res["recorded"]
    df = read_cycles(db)
    assert r["n"] == len(df) and r["sel"] == len(df) // 3 and r["cycle"] == str(int(df["cycle"].iloc[r["sel"]]))
    row = df.iloc[r["sel"]]
    if r["measured_obj"] is not None:
        assert np.allclose(r["measured_obj"], [row[f"measured_{c}_m"] for c in "xyz"], atol=1e-5)
    import importlib.util  # the script beside this file (not a package: it runs inside the namespace)

    spec = importlib.util.spec_from_file_location("browser_session", Path(__file__).with_name("browser_session.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    HTML_EVENT = mod.HTML_EVENT

    assert HTML_EVENT in r["html_event_cells"] and r["html_elements"] == 0 and not r["pwned"]
    assert r["tables"] >= 3
    hosts = {urlparse(u).hostname for u in res["requests"] if not u.startswith(("data:", "blob:"))}
    assert hosts == {"127.0.0.1"}, hosts
    assert res["view_exit"] == 0
    for name in ("web-live.png", "web-recorded.png", "web-report.png"):
        assert (REPO / "docs" / "images" / name).stat().st_size > 20000


@pytest.mark.timeout(320)
def test_simulate_report_is_the_page_in_one_file(session):
    res, db = session
    assert res["sim_exit"] == 0
    r = res["report"]
    folder = db.parent / "sim"
    a = np.load(folder / "arrays_closed.npz")
    assert r["n"] == len(a["t_s"]) and r["plots"] == 6 and r["tables"] >= 4 and r["rendered"]
    import pandas as pd

    k = r["sel"]  # the slider's cycle: its time, its true position error and true pose, from the arrays
    assert abs(pd.Timestamp(str(a["times_utc"][k])).timestamp() - r["t"]) < 1e-6
    if a["mode"][k] == "track" and not a["rate_limited"][k]:
        assert abs(r["pos_mm"] - a["position_error_m"][k] * 1e3) < 1e-3
    assert np.allclose(r["true_obj"], a["true_center_m"][k], atol=1e-5)
    assert all(u.startswith(("file:", "blob:", "data:")) for u in res["report_requests"]), res["report_requests"]

"""The operator's page: how fast it loads from localhost, how often it updates, and what it costs the runtime.

Ours: ``cabletrack run --backend twin`` (mosaic-30m, 8 cameras, fast mode, 1 Hz frames, 12x real time:
a cycle every 0.42 s of wall time) with the page open in Debian's Chromium (Playwright, inside
``unshare -n`` with loopback only, as the tests): the page's load time (navigation to the first cycle
drawn, and the browser's own DOMContentLoaded / load), over 5 loads; the cycles and camera-view
rounds the page receives per second over 10 s; the cycle's wall time (p50 / p99 from the telemetry)
and the share of cycles in HOLD while the page is open; the service's CPU time per cycle (the
page's server, feed and thumbnails run in its process) and Chromium's CPU use. Baseline, in the
same run: the same run without the page (``--no-web``), its cycles, CPU time per cycle and HOLD
share. On a shared machine the wall times follow the other jobs' load; the CPU time per cycle does not. Also the load time of a recording's
page (``cabletrack view`` of that run's telemetry).

The page's own marks (ms from the navigation's start): ct:module (its script runs), ct:scene (the
plant fetched), ct:3d (the WebGL scene built: software GL here, SwiftShader), ct:first-cycle.

Benchmarks measure; they never assert.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SPEED, FRAME_RATE, LOADS, WATCH_S = 12, 1, 5, 10.0


def _cycles(db) -> dict:
    import numpy as np

    from cabletrack.runtime.telemetry import read_cycles

    df = read_cycles(db).iloc[3:]  # the first cycles slew from the stow
    c = np.array([lat.get("cycle", np.nan) for lat in df["latency_s"]], float)
    return {"cycles": int(len(df)), "cycle_p50_s": round(float(np.nanmedian(c)), 4),
            "cycle_p99_s": round(float(np.nanpercentile(c, 99)), 4),
            "hold_fraction": round(float((df["state"] == "HOLD").mean()), 3)}


def _cpu_s(pid) -> float:
    """CPU time (user + system) of a process so far [s]."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _chromium_cpu_s() -> float:
    tot = 0.0
    for p in Path("/proc").iterdir():
        try:
            if p.name.isdigit() and b"chromium" in (p / "cmdline").read_bytes()[:300]:
                tot += _cpu_s(p.name)
        except OSError:
            pass
    return tot


def _count(db) -> int:
    import sqlite3

    if not Path(db).exists():
        return 0
    try:
        con = sqlite3.connect(f"{Path(db).resolve().as_uri()}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT COUNT(*) FROM cycles").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:  # being created
        return 0


def _window(pid, db, seconds: float) -> dict:
    """The service's cycles and CPU time over ``seconds`` of wall time, once it has run 4 cycles."""
    t_end = time.monotonic() + 120
    while _count(db) < 4 and time.monotonic() < t_end:
        time.sleep(0.2)
    c0, n0, c_chr, t0 = _cpu_s(pid), _count(db), _chromium_cpu_s(), time.perf_counter()
    time.sleep(seconds)
    dt = time.perf_counter() - t0
    n = _count(db) - n0
    cpu = _cpu_s(pid) - c0
    return {"service_cycles_per_s": round(n / dt, 2), "service_cpu_cores": round(cpu / dt, 3),
            "service_cpu_per_cycle_s": round(cpu / n, 4) if n else None,
            "chromium_cpu_cores": round((_chromium_cpu_s() - c_chr) / dt, 3)}


def _inner(out: Path) -> None:
    sys.path.insert(0, str(HERE.parent / "tests" / "web"))
    from browser_session import ARGS, start, stop, wait
    from playwright.sync_api import sync_playwright

    work = Path(tempfile.mkdtemp(prefix="bench-web-"))
    py, env = sys.executable, dict(os.environ)
    common = ["--plant", "mosaic-30m", "--start", "2026-06-21T12:00:00Z", "--hours", "2", "--speed", str(SPEED),
              "--frame-rate", str(FRAME_RATE)]
    res: dict = {"speed": SPEED, "frame_rate_hz": FRAME_RATE}
    # baseline: the same run without the page
    base = subprocess.Popen([py, "-m", "cabletrack", "run", *common, "--telemetry", str(work / "base.db"), "--no-web"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    res["without_page"] = _window(base.pid, work / "base.db", WATCH_S)
    stop(base)
    res["without_page"].update(_cycles(work / "base.db"))
    run, url = start([py, "-m", "cabletrack", "run", *common, "--telemetry", str(work / "run.db"), "--web-port", "0"],
                     env, "cabletrack run", r"operator's page: (\S+)")
    view = None
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=ARGS)
            loads, dom, load_ev, marks = [], [], [], []
            for _ in range(LOADS):
                page = browser.new_page(viewport={"width": 1400, "height": 1700})
                t0 = time.perf_counter()
                page.goto(url)
                wait(page, "window.ct && ct.ready && ct.last && ct.plotUpdates > 0 && ct.renders > 0")
                loads.append(time.perf_counter() - t0)
                n = page.evaluate("performance.getEntriesByType('navigation')[0].toJSON()")
                dom.append(n["domContentLoadedEventEnd"] / 1e3)
                load_ev.append(n["loadEventEnd"] / 1e3)
                marks.append(page.evaluate("Object.fromEntries(performance.getEntriesByType('mark').map((m) => [m.name, Math.round(m.startTime)]))"))
                page.close()
            page = browser.new_page(viewport={"width": 1400, "height": 1700})
            page.goto(url)
            wait(page, "window.ct && ct.ready && ct.cycles >= 1")
            t0 = time.perf_counter()
            c0, v0 = page.evaluate("[ct.cycles, ct.views]")
            window = _window(run.pid, work / "run.db", WATCH_S)
            c1, v1 = page.evaluate("[ct.cycles, ct.views]")
            dt = time.perf_counter() - t0
            res["with_page"] = {"page_load_s": sorted(round(x, 3) for x in loads),
                                "dom_content_loaded_s": sorted(round(x, 3) for x in dom),
                                "load_event_s": sorted(round(x, 3) for x in load_ev),
                                "page_marks_ms": marks,
                                "page_cycles_per_s": round((c1 - c0) / dt, 2), "page_view_rounds_per_s": round((v1 - v0) / dt, 2),
                                "cameras": page.evaluate("Object.keys(ct.camCards).length"), **window}
            stop(run)
            res["with_page"].update(_cycles(work / "run.db"))
            view, vurl = start([py, "-m", "cabletrack", "view", str(work / "run.db"), "--port", "0"], env,
                               "cabletrack view", r"recording's page: (\S+)")
            rec = []
            for _ in range(LOADS):
                page = browser.new_page(viewport={"width": 1400, "height": 1700})
                t0 = time.perf_counter()
                page.goto(vurl)
                wait(page, "window.ct && ct.ready && ct.sel >= 0 && ct.renders > 0")
                rec.append(time.perf_counter() - t0)
                page.close()
            res["recorded_page_load_s"] = sorted(round(x, 3) for x in rec)
            browser.close()
    finally:
        stop(run)
        if view is not None:
            stop(view)
    out.write_text(json.dumps(res))


def _in_process() -> dict:
    """The page's own work per cycle in the service's process, timed alone (p50 over 40 cycles of a
    slow slew, so that the cable model warm-starts as it does along a run): one cycle's message (the
    cables' shapes at the measured pose by the catenary model, the row, the JSON text), and one round of
    the 8 cameras' views (the predicted LEDs with occlusion, the JSON). Baseline: the cycle's own
    wall time without the page, from the end-to-end run's telemetry (cycle_p50_s)."""
    import datetime as _dt

    import numpy as np

    from cabletrack.control.safety import stow_pose
    from cabletrack.plant import load_plant
    from cabletrack.runtime.backends import Blobs, Frame
    from cabletrack.runtime.status import Snapshot, StatusBoard
    from cabletrack.web.live import status_message
    from cabletrack.web.scene import CableShapes
    from cabletrack.web.views import ViewTap, view_dict

    plant = load_plant("mosaic-30m")
    shapes, board = CableShapes(plant), StatusBoard()
    t0 = _dt.datetime(2026, 6, 21, 12, tzinfo=_dt.timezone.utc)
    cov = np.diag([1e-6] * 3 + [4e-6] * 3)
    msg_s, msg_bytes = [], 0
    for k in range(40):
        T = stow_pose(plant)
        T[:3, 3] += [0.02 * k, -0.01 * k, 0.05 * k]
        snap = Snapshot(cycle=k, time=t0 + _dt.timedelta(seconds=5 * k), state="TRACKING", target_T_W_R=T,
                        measured_T_W_R=T, measured_valid=True, covariance=cov, tensions_n=np.full(8, 2000.0))
        board.publish(snap)
        w0 = time.perf_counter()
        text = json.dumps(status_message(snap, shapes.at(T), []))
        msg_s.append(time.perf_counter() - w0)
        msg_bytes = len(text)

    class _Frames:
        cameras = tuple(c.name for c in plant.cameras)

        def frames(self):
            return iter(())

        def close(self):
            pass

    tap = ViewTap(_Frames(), board, plant)
    for c in tap.cameras:
        tap._latest[c] = Frame(c, 0, t0, 1e-3, blobs=Blobs(np.full((10, 2), 500.0), np.full(10, np.nan)))
    view_s = []
    for _ in range(40):
        w0 = time.perf_counter()
        tap._put_views()
        json.dumps({"type": "views", "views": [view_dict(v) for v in board.views().values()]})
        view_s.append(time.perf_counter() - w0)
    return {"cycle_message_p50_s": round(float(np.median(msg_s)), 4), "cycle_message_bytes": msg_bytes,
            "views_round_p50_s": round(float(np.median(view_s)), 4), "views_rounds_per_s": 4}


def run() -> dict:
    """Re-run this file inside a network namespace (loopback only) and return what it measured,
    with the page's own work per cycle timed in this process."""
    res = {"in_process": _in_process()}
    res.update(_end_to_end())
    return res


def _end_to_end() -> dict:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "web.json"
        cmd = " ".join(shlex.quote(str(a)) for a in (sys.executable, __file__, "--inner", out))
        src = str(HERE.parent / "src")
        env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
        proc = subprocess.run(["unshare", "-n", "sh", "-c", f"ip link set lo up && exec {cmd}"], env=env,
                              capture_output=True, text=True, timeout=600)
        if proc.returncode != 0 or not out.exists():
            return {"error": proc.stderr[-2000:]}
        return json.loads(out.read_text())


if __name__ == "__main__":
    if sys.argv[1:2] == ["--inner"]:
        _inner(Path(sys.argv[2]))
    else:
        print(json.dumps(run(), indent=2))

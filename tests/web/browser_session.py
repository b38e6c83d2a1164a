"""The browser session of tests/web/test_page.py, run inside a network namespace (``unshare -n``, lo up).

Starts ``cabletrack run --backend twin`` (fast mode, a scaled clock) with the operator's page,
drives Debian's Chromium through Playwright against it, then serves the run's telemetry as a
recording (``cabletrack view``) with an event whose text is HTML; writes what it saw as JSON
(argv[2]) and the screenshots into argv[3]. The test asserts; this script only observes.
Every process it starts is stopped by its PID.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run", "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
HTML_EVENT = '<img src=x onerror="window.pwned=1"><b>bold</b> & more'


def start(cmd, env, what: str, pattern: str, timeout_s: float = 60.0):
    """A subprocess and the URL it prints on stderr (``pattern``'s group 1)."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        line = proc.stderr.readline()
        if not line:
            if proc.poll() is not None:
                raise RuntimeError(f"{what} exited: {proc.stderr.read()}")
            continue
        m = re.search(pattern, line)
        if m:
            return proc, m.group(1)
    proc.kill()
    raise RuntimeError(f"{what} printed no URL within {timeout_s} s")


def stop(proc, timeout_s: float = 60.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
    return proc.returncode


def js(page, expr):
    return page.evaluate(expr)


def wait(page, expr: str, timeout: float = 30000) -> None:
    """Poll ``expr`` until it is truthy (Playwright's wait_for_function evaluates a string in the page,
    which the page's Content-Security-Policy forbids: evaluate from outside instead)."""
    t_end = time.monotonic() + timeout / 1000
    while not page.evaluate(f"(() => {{ try {{ return !!({expr}); }} catch (e) {{ return false; }} }})()"):
        if time.monotonic() > t_end:
            raise TimeoutError(f"the page never met: {expr}")
        time.sleep(0.05)


def main(work: Path, out_json: Path, images: Path) -> None:
    from playwright.sync_api import sync_playwright

    from cabletrack.runtime.users import Users, write_users

    work.mkdir(parents=True, exist_ok=True)
    images.mkdir(parents=True, exist_ok=True)
    users = Users([], "users.toml").with_user("olga", "operator", "operator-pass").with_user("vic", "viewer", "viewer-pass")
    write_users(users, work / "users.toml")
    # long HOLD and pose timeouts: on a loaded machine a late cycle holds, and only the operator stows
    (work / "run.toml").write_text('plant = "mosaic-30m"\n[timeouts]\nhold_s = 36000\npose_s = 36000\n'
                                   '[web]\nport = 0\nusers = "users.toml"\n')
    db = work / "run.db"
    env = dict(os.environ)
    py = sys.executable
    res: dict = {"requests": [], "report_requests": []}
    run, url = start([py, "-m", "cabletrack", "run", "--config", str(work / "run.toml"), "--start",
                      "2026-06-21T12:00:00Z", "--hours", "2", "--speed", "12", "--frame-rate", "1",
                      "--telemetry", str(db)], env, "cabletrack run", r"operator's page: (\S+)")
    res["url"] = url
    # a simulated hour beside it, whose report.html is the self-contained page (opened from disk below)
    sim = subprocess.Popen(["nice", "-n", "19", py, "-m", "cabletrack", "simulate", "--plant", "mosaic-30m", "--date", "2026-06-21",
                            "--start", "13:00", "--hours", "1", "--step", "60s", "--kinematics", "straight",
                            "--out", str(work / "sim"), "--json"], env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
    view = None
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1700})
            page.on("request", lambda r: res["requests"].append(r.url))
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            # --- load, then the live updates ----------------------------------------------------
            t0 = time.perf_counter()
            page.goto(url)
            wait(page, "window.ct && ct.ready && ct.rows && ct.rows.t.length > 0", timeout=30000)
            res["load_s"] = time.perf_counter() - t0
            res["timing"] = js(page, "(() => { const n = performance.getEntriesByType('navigation')[0]; "
                                     "return {dom_ms: n.domContentLoadedEventEnd, load_ms: n.loadEventEnd}; })()")
            wait(page, "ct.cycles >= 2 && ct.views >= 1", timeout=30000)
            c0, v0, r0, t1 = js(page, "ct.cycles"), js(page, "ct.views"), js(page, "ct.renders"), time.perf_counter()
            p_first = js(page, "ct.objects.measured.position.toArray()")
            wait(page, f"ct.cycles >= {c0 + 3} && ct.views >= {v0 + 3}", timeout=90000)
            dt = time.perf_counter() - t1
            res["cycle_rate_hz"] = (js(page, "ct.cycles") - c0) / dt
            res["view_rate_hz"] = (js(page, "ct.views") - v0) / dt
            res["renders"] = js(page, "ct.renders") - r0
            res["moved_m"] = js(page, "ct.objects.measured.position.toArray()")
            res["first_m"] = p_first
            # what the page shows of its latest cycle, read back in one go
            res["shown"] = js(page, """(() => { const r = ct.rows, i = r.t.length - 1, p = ct.plots;
                return {cycle: r.cycle[i], pos_text: document.getElementById('r-pos').textContent,
                  axis_text: document.getElementById('r-axis').textContent,
                  state: document.getElementById('state').textContent, tensions: r.tensions_n[i],
                  measured_obj: ct.objects.measured.visible ? ct.objects.measured.position.toArray() : null,
                  target_obj: ct.objects.target.position.toArray(),
                  plot_pos_mm: p[0].u.data[1][p[0].u.data[1].length - 1], plot_t: p[0].u.data[0][p[0].u.data[0].length - 1],
                  plot_tension_kN: p[3].u.data[1][p[3].u.data[1].length - 1], row_t: r.t[i],
                  cables: ct.objects.cables.map((l) => l.visible ? Array.from(l.geometry.attributes.position.array) : null),
                  cams: Object.fromEntries(Object.entries(ct.camCards).map(([k, c]) => [k, [c.drawn || 0, c.detected, c.predicted]]))}; })()""")
            page.screenshot(path=str(images / "web-live.png"), full_page=True)
            # --- a viewer: sees, may not command (the server refuses) ------------------------------
            page.fill("#login-name", "vic")
            page.fill("#login-password", "viewer-pass")
            page.click("#login-button")
            wait(page, "ct.session && ct.session.role === 'viewer'", timeout=10000)
            res["viewer_stow_button_disabled"] = js(page, "document.querySelector('[data-cmd=stow]').disabled")
            res["viewer_stow"] = js(page, "ct.sendCommand('stow').then((r) => r.status)")
            res["no_csrf"] = js(page, """fetch('/api/command', {method: 'POST', credentials: 'same-origin',
                headers: {'Content-Type': 'application/json'}, body: JSON.stringify({command: 'stow'})}).then((r) => r.status)""")
            res["cookie_visible_to_js"] = js(page, "document.cookie")
            page.click("#logout")
            wait(page, "ct.session === null", timeout=10000)
            # --- an operator: Stow, and the state changes -----------------------------------------
            page.fill("#login-name", "olga")
            page.fill("#login-password", "operator-pass")
            page.click("#login-button")
            wait(page, "ct.session && ct.session.role === 'operator'", timeout=10000)
            res["state_before_stow"] = js(page, "document.getElementById('state').textContent")
            page.click("[data-cmd=stow]")
            wait(page, "document.getElementById('cmd-msg').textContent.includes('sent')", timeout=10000)
            res["cmd_msg"] = js(page, "document.getElementById('cmd-msg').textContent")
            wait(page, "document.getElementById('state').textContent === 'STOW'", timeout=90000)
            res["state_after_stow"] = js(page, "document.getElementById('state').textContent")
            res["stow_event_on_page"] = js(page, "ct.events.some((e) => e.kind === 'command' && e.reason.includes('stow by olga'))")
            res["errors"] = errors
            # --- the run ends; its telemetry, with an HTML event, served as a recording -----------
            res["run_exit"] = stop(run, 120)
            from cabletrack.runtime.states import Event
            from cabletrack.runtime.telemetry import TelemetryWriter, read_cycles

            last = read_cycles(db)["time_utc"].iloc[-1].to_pydatetime()
            with TelemetryWriter(db) as w:
                w.write_event(Event(last, "note", "STOW", "STOW", HTML_EVENT), cycle=None)
            view, vurl = start([py, "-m", "cabletrack", "view", str(db), "--port", "0"], env, "cabletrack view",
                               r"recording's page: (\S+)")
            rec = browser.new_page(viewport={"width": 1400, "height": 1700})
            rec.on("request", lambda r: res["requests"].append(r.url))
            rec.on("pageerror", lambda e: errors.append(str(e)))
            t0 = time.perf_counter()
            rec.goto(vurl)
            wait(rec, "window.ct && ct.ready", timeout=30000)
            res["recorded_load_s"] = time.perf_counter() - t0
            rec.evaluate("""(() => { const s = document.getElementById('slider');
                s.value = String(Math.floor(ct.rows.t.length / 3)); s.dispatchEvent(new Event('input')); })()""")
            res["recorded"] = js(rec, """(() => ({n: ct.rows.t.length, sel: ct.sel, cycle: document.getElementById('r-cycle').textContent,
                pos_text: document.getElementById('r-pos').textContent,
                measured_obj: ct.objects.measured.visible ? ct.objects.measured.position.toArray() : null,
                html_event_cells: Array.from(document.querySelectorAll('#events td')).filter((td) => td.textContent.includes('bold')).map((td) => td.textContent),
                html_elements: document.querySelectorAll('#events img, #events b').length, pwned: window.pwned === 1,
                tables: document.querySelectorAll('#tables table').length}))()""")
            rec.screenshot(path=str(images / "web-recorded.png"), full_page=True)
            # --- simulate's report.html: the same page in one file, from disk, with no server ----
            res["sim_exit"] = sim.wait(timeout=120)
            rep = browser.new_page(viewport={"width": 1400, "height": 1700})
            rep.on("request", lambda r: res["report_requests"].append(r.url))
            rep.on("pageerror", lambda e: errors.append(str(e)))
            rep.goto((work / "sim" / "report.html").as_uri())
            wait(rep, "window.ct && ct.ready && ct.sel >= 0")
            res["report"] = js(rep, """(() => ({n: ct.rows.t.length, sel: ct.sel, t: ct.rows.t[ct.sel],
                pos_mm: ct.plots[0].u.data[1][ct.sel], true_obj: ct.objects.truth.position.toArray(),
                plots: ct.plots.length, tables: document.querySelectorAll('#tables table').length,
                rendered: ct.renders > 0}))()""")
            rep.screenshot(path=str(images / "web-report.png"), full_page=True)
            browser.close()
    finally:
        stop(run)
        stop(sim)
        if view is not None:
            res["view_exit"] = stop(view)
    out_json.write_text(json.dumps(res))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]))

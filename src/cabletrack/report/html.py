"""A self-contained HTML report of a simulated day: figures embedded as base64 PNGs, the summary
figures of both loops side by side, the twin's drawn errors, the settings and the events.

``write_report`` writes to a temporary file next to the target and renames it, so that a failure
never leaves a half-written report over a good one.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from cabletrack.exchange.atomic import write_text

from . import plots

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em;max-width:1200px;color:#222}
h1{font-size:1.6em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;font-size:0.9em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f4f4f4}td.l,th.l{text-align:left}.ok{color:#137333;font-weight:bold}.bad{color:#b3261e;font-weight:bold}
img{max-width:100%}pre{background:#f7f7f7;padding:8px;font-size:0.8em;overflow-x:auto}
.pair{display:flex;gap:1em;flex-wrap:wrap}.pair>div{flex:1;min-width:400px}
"""

_ROWS = [  # key, label, scale, unit, requirement key (or None)
    ("position_error_p50_m", "position error p50", 1e3, "mm", None),
    ("position_error_p95_m", "position error p95", 1e3, "mm", "position_tolerance_m"),
    ("position_error_max_m", "position error max", 1e3, "mm", None),
    ("axis_error_p95_rad", "axis error p95", 1e3, "mrad", None),
    ("measurement_error_p95_m", "measurement error p95", 1e3, "mm", "measurement_tolerance_m"),
    ("time_within_tolerance_fraction", "time within 40 mm", 100, "%", None),
    ("measurements_used_fraction", "measurements used", 100, "%", None),
    ("safe_fraction", "steps in the safe set (true receiver)", 100, "%", None),
    ("tracking_steps", "tracking steps", 1, "", None),
    ("slewing_steps", "slewing steps (rate-limited, not counted)", 1, "", None),
    ("stowed_steps", "stowed steps", 1, "", None),
    ("wall_time_s", "wall time", 1, "s", None),
    ("realtime_factor", "faster than real time", 1, "x", None),
]


def _fmt(v, scale):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    if isinstance(v, (bool, np.bool_)):
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(int(v * scale))
    x = v * scale
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.2f}"


def summary_table(closed: dict, opened: dict | None) -> str:
    """HTML table of the summary figures, closed loop and open loop side by side."""
    head = "<tr><th class='l'>figure</th><th>closed loop</th>" + ("<th>open loop</th>" if opened else "") + "<th>requirement</th></tr>"
    rows = []
    for key, label, scale, unit, req in _ROWS:
        v = closed.get(key)
        cells = f"<td class='l'>{html.escape(label)}{' [' + unit + ']' if unit else ''}</td>"
        cls = ""
        req_txt = ""
        if req and closed.get(req) is not None and v is not None and np.isfinite(v):
            cls = "ok" if v <= closed[req] else "bad"
            req_txt = f"&le; {_fmt(closed[req], scale)}"
        cells += f"<td class='{cls}'>{_fmt(v, scale)}</td>"
        if opened:
            cells += f"<td>{_fmt(opened.get(key), scale)}</td>"
        cells += f"<td>{req_txt}</td>"
        rows.append(f"<tr>{cells}</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def events_table(events, times=None, timezone: str | None = None, limit: int = 400) -> str:
    """HTML table of events (t [s], local time when times are given, kind, message)."""
    if not events:
        return "<p>No events.</p>"
    rows = []
    t0 = times[0] if times is not None and len(times) else None
    for e in events[:limit]:
        when = ""
        if t0 is not None:
            import pandas as pd

            ts = t0 + pd.Timedelta(seconds=float(e.t_s))
            when = (ts.tz_convert(timezone) if timezone else ts).strftime("%H:%M:%S")
        rows.append(f"<tr><td>{float(e.t_s):.0f}</td><td>{when}</td><td class='l'>{html.escape(e.kind)}</td>"
                    f"<td class='l'>{html.escape(e.message)}</td></tr>")
    more = f"<p>... {len(events) - limit} more events in summary.json.</p>" if len(events) > limit else ""
    return ("<table><tr><th>t [s]</th><th>local</th><th class='l'>kind</th><th class='l'>message</th></tr>"
            + "".join(rows) + "</table>" + more)


def _img(fig, alt):
    return f"<img alt='{html.escape(alt)}' src='data:image/png;base64,{plots.png_base64(fig)}'>"


def render_report(plant, closed, opened=None, *, summary: dict | None = None, title: str | None = None) -> str:
    """The report's HTML text for a closed-loop DayResult (and the open loop on the same seed)."""
    sc = closed.summary()
    so = opened.summary() if opened is not None else None
    s = closed.settings
    title = title or f"cabletrack: {plant.name}, {s.get('date') or s.get('start')}, {s['mode']} mode"
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"]
    parts.append(
        f"<p>Digital twin of <b>{html.escape(plant.name)}</b>: the tracker follows the sun on a true plant with "
        f"seeded model errors, wind ({s['wind']['mean_m_s']:.1f} m/s mean, turbulence intensity "
        f"{s['wind']['turbulence_intensity']:.2f}) and camera noise; step {s['step_s']:.0f} s, seed {s['seed']}, "
        f"sensor: {html.escape(s['sensor_backend'])}. Errors count while tracking (not while stowed or slewing "
        "under the winches' rate limit). The open loop runs on the same seed: same true plant, wind, faults.</p>")
    if not closed.finished:
        parts.append("<p class='bad'>The run stopped before the end: the figures cover what was simulated.</p>")
    parts.append("<h2>Summary</h2>" + summary_table(sc, so))
    figs = [
        ("Sun path and the receiver in plan", plots.fig_sun_path(closed, plant)),
        ("Plant and trajectory (3D)", plots.fig_plant_3d(closed, plant)),
        ("Positioning and axis error", plots.fig_errors(closed, plant, opened)),
        ("Measurement error", plots.fig_measurement(closed, plant)),
        ("Histograms", plots.fig_histograms(closed, plant, opened)),
        ("Cables (closed loop)", plots.fig_cables(closed, plant)),
    ]
    if opened is not None:
        figs.append(("Cables (open loop)", plots.fig_cables(opened, plant)))
    figs.append(("Wind and temperature", plots.fig_environment(closed, plant)))
    for name, fig in figs:
        parts.append(f"<h2>{html.escape(name)}</h2>{_img(fig, name)}")
    parts.append("<h2>Events (closed loop)</h2>" + events_table(closed.events, closed.times, plant.site.timezone))
    if opened is not None:
        parts.append("<h2>Events (open loop)</h2>" + events_table(opened.events, opened.times, plant.site.timezone))
    parts.append("<h2>The twin's drawn errors</h2><pre>" + html.escape(json.dumps(closed.twin, indent=1)) + "</pre>")
    parts.append("<h2>Settings and versions</h2><pre>" + html.escape(json.dumps(s, indent=1, default=str)) + "</pre>")
    if summary is not None:
        parts.append("<h2>summary.json</h2><pre>" + html.escape(json.dumps(summary, indent=1, default=str)) + "</pre>")
    parts.append("</body></html>")
    return "".join(parts)


def write_report(path, plant, closed, opened=None, **kwargs) -> Path:
    """Write the report to ``path`` atomically (temporary file, then rename). Returns the path."""
    path = Path(path)
    text = render_report(plant, closed, opened, **kwargs)
    return write_text(path, text)

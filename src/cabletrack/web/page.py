"""The page's HTML: served (scripts from /static) or self-contained (one file, data and scripts inlined).

The self-contained page (``simulate``'s report.html) is the served page with its styles inlined,
the plotting library inlined as a script, the data as a JSON script element (``<`` written as
``\\u003c``, so no text in the data can end the element), and the two ES modules (three.js and the
page's own) carried as base64 text and started from ``blob:`` URLs: a file opened from disk, with
no server and no network.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

__all__ = ["STATIC", "page_html", "standalone_html", "write_standalone"]

STATIC = Path(__file__).resolve().parent / "static"
THREE = "vendor/three.module.min.js"


def _template() -> str:
    return (STATIC / "index.html").read_text(encoding="utf-8")


def page_html(*, mode: str, title: str) -> str:
    """The served page (scripts and styles from /static/)."""
    head = ('<link rel="stylesheet" href="/static/vendor/uPlot.min.css"><link rel="stylesheet" href="/static/style.css">'
            '<script src="/static/vendor/uPlot.iife.min.js"></script>')
    tail = '<script type="module" src="/static/app.js"></script>'
    return (_template().replace("{{title}}", html.escape(title)).replace("{{mode}}", html.escape(mode))
            .replace("{{head}}", head).replace("{{tail}}", tail))


def _data_json(data) -> str:
    return json.dumps(data, allow_nan=False, separators=(",", ":")).replace("<", "\\u003c")


def standalone_html(scene: dict, history: dict, *, title: str) -> str:
    """The self-contained page of a recording (module docstring)."""
    css = (STATIC / "vendor" / "uPlot.min.css").read_text(encoding="utf-8") + (STATIC / "style.css").read_text(encoding="utf-8")
    uplot = (STATIC / "vendor" / "uPlot.iife.min.js").read_text(encoding="utf-8").replace("</", "<\\/")
    b64 = lambda p: base64.b64encode((STATIC / p).read_bytes()).decode("ascii")  # noqa: E731
    head = "<style>" + css.replace("</", "<\\/") + "</style><script>" + uplot + "</script>"
    data = {"scene": {**scene, "mode": "recorded", "logins": False}, "history": history}
    boot = ("(function(){function u(id,t){var s=atob(document.getElementById(id).textContent),b=new Uint8Array(s.length);"
            "for(var i=0;i<s.length;i++)b[i]=s.charCodeAt(i);return URL.createObjectURL(new Blob([b],{type:'text/javascript'}));}"
            f"var three=u('ct-three');var app=atob(document.getElementById('ct-app').textContent).split('./{THREE}').join(three);"
            "import(URL.createObjectURL(new Blob([app],{type:'text/javascript'})));})();")
    tail = (f'<script type="application/json" id="ct-data">{_data_json(data)}</script>'
            f'<script type="text/plain" id="ct-three">{b64(THREE)}</script>'
            f'<script type="text/plain" id="ct-app">{b64("app.js")}</script><script>{boot}</script>')
    return (_template().replace("{{title}}", html.escape(title)).replace("{{mode}}", "recorded")
            .replace("{{head}}", head).replace("{{tail}}", tail))


def write_standalone(path, scene: dict, history: dict, *, title: str) -> Path:
    """Write the self-contained page atomically (a temporary file, then a rename)."""
    from cabletrack.exchange.atomic import write_text

    return write_text(Path(path), standalone_html(scene, history, title=title))

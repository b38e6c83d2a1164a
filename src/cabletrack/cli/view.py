"""`cabletrack view DIR|telemetry.db`: the operator's page for a recorded run, with a time slider.

DIR is a ``simulate`` output folder (summary.json, arrays_closed.npz) or a folder holding one
telemetry database; a file is a telemetry database. The page is served on 127.0.0.1 until Ctrl-C;
``--out page.html`` writes it as one self-contained file instead (as ``simulate``'s report.html).
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer

from .common import err_console, fail


def register(app: typer.Typer) -> None:
    @app.command("view")
    def view(source: Path = typer.Argument(..., help="A simulate output folder, or a telemetry database."),
             host: str = typer.Option("127.0.0.1", "--host", help="Address to serve on (127.0.0.1: this machine only)."),
             port: int = typer.Option(8766, "--port", help="TCP port (0: any free one)."),
             out: Path = typer.Option(None, "--out", help="Write a self-contained page to this file instead of serving."),
             ) -> None:
        """The operator's page for a recorded run: 3D view, time series, events and settings, with a time slider."""
        from cabletrack.web.data import HistoryError, load_history
        from cabletrack.web.page import write_standalone
        from cabletrack.web.scene import scene_dict
        from cabletrack.web.service import WebError, start_recorded

        try:
            history, plant = load_history(source)
        except HistoryError as err:
            fail(str(err))
        if out is not None:
            write_standalone(out, scene_dict(plant), history, title=f"cabletrack: {plant.name}, {source.name}")
            err_console.print(f"page: {out}", highlight=False)
            return
        try:
            server = start_recorded(history, plant, host=host, port=port)
        except WebError as err:
            fail(str(err))
        done = threading.Event()
        previous = {s: signal.signal(s, lambda *_: done.set()) for s in (signal.SIGTERM, signal.SIGINT)}
        err_console.print(f"recording's page: {server.url} (Ctrl-C to stop)", highlight=False)
        try:
            done.wait()
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
            server.stop()

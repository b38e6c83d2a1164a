"""`cabletrack twin serve`: the true plant as a separate process behind the protocols.

``cabletrack twin serve --plant P [--speed S --start ISO --cameras a,b --base-address 127.0.0.2
--seed N --truth FILE --canopen INTERFACE:CHANNEL --outage CAMERA:START_S:DURATION_S ...]`` serves each camera as a GigE Vision camera on its own loopback address (run it inside
``unshare -n`` after ``ip link set lo up`` and ``ip addr add 127.0.0.N/32 dev lo`` for each; docs/hil.md),
and (``--canopen``) each winch as a CiA 402 drive node; each ``--outage`` switches a camera off at START_S
seconds of the twin's time after its start and on again DURATION_S later (its address silent meanwhile:
a camera power-cycled on the plant); prints one JSON line ``{"ready": true, "addresses": {...}, "pid": ...}`` when the cameras are up, and
runs until SIGTERM or SIGINT, then prints its counts as a JSON line and exits 0.
"""

from __future__ import annotations

import datetime as _dt
import json as _json
import os
import signal
import sys
import threading

import typer

from .common import fail

app = typer.Typer(no_args_is_help=True, help="The digital twin as a separate process: `twin serve`.")


@app.command()
def serve(plant: str = typer.Option(..., "--plant", help="A preset name or a plant TOML file."),
          speed: float = typer.Option(1.0, "--speed", help="Twin time per wall time (1: real time)."),
          start: str = typer.Option(None, "--start", help="The twin's start time, ISO-8601 with its offset (default now)."),
          cameras: str = typer.Option(None, "--cameras", help="Comma-separated camera names (default all)."),
          base_address: str = typer.Option("127.0.0.2", "--base-address", help="The first camera's loopback address."),
          seed: int = typer.Option(0, "--seed", help="The twin's seed (as `run --seed`)."),
          hours: float = typer.Option(24.0, "--hours", help="How long the twin's weather is sampled [h]."),
          truth: str = typer.Option(None, "--truth", help="A file the true pose is written to (HIL telemetry)."),
          canopen: str = typer.Option(None, "--canopen", help="Serve the winches as CiA 402 drives on INTERFACE:CHANNEL "
                                                              "(python-can's names, e.g. udp_multicast:239.74.163.2)."),
          outage: list[str] = typer.Option(None, "--outage", metavar="CAMERA:START_S:DURATION_S",
                                           help="Switch a camera off START_S seconds of twin time after the start, "
                                                "on again DURATION_S later (its address silent meanwhile: a "
                                                "power-cycled camera). Repeatable.")) -> None:
    """Serve the twin's cameras as GigE Vision cameras (frames rendered from the true receiver pose)."""
    from cabletrack.plant import PlantError, load_plant
    from cabletrack.runtime.backends import parse_utc
    from cabletrack.runtime.twin_serve import TwinServer, parse_outage, serve as run_server

    try:
        if not speed > 0:
            raise ValueError(f"--speed must be > 0, got {speed}")
        if not hours > 0:
            raise ValueError(f"--hours must be > 0, got {hours}")
        p = load_plant(plant)
        names = [c.strip() for c in cameras.split(",")] if cameras else None
        known = [c.name for c in p.cameras]
        unknown = [c for c in names or [] if c not in known]
        if unknown:
            raise ValueError(f"--cameras: unknown camera(s) {unknown}; the plant {p.name!r} has {known}")
        bus = None
        if canopen is not None:
            interface, sep, channel = canopen.partition(":")
            if not (sep and interface and channel):
                raise ValueError(f"--canopen must be INTERFACE:CHANNEL (e.g. udp_multicast:239.74.163.2), got {canopen!r}")
            bus = {"interface": interface, "channel": channel, "twin": True}
        outages = [parse_outage(o) for o in outage or []]
        t0 = parse_utc(start, "--start") if start else _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0)
        server = TwinServer(p, t0, speed=speed, cameras=names, base_address=base_address, seed=seed, hours=hours,
                            truth_path=truth, canopen=bus, outages=outages)
    except (PlantError, ValueError, OSError) as err:
        fail(str(err))
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())

    def ready():
        print(_json.dumps({"ready": True, "addresses": server.addresses, "pid": os.getpid(),
                           "start_utc": t0.isoformat(), "speed": speed, "unix": server.clock_started_unix,
                           "outages": [o._asdict() for o in server.outages]}), flush=True)

    try:
        run_server(server, stop, on_ready=ready)
    finally:
        stats = server.stats()
        server.close()
    print(_json.dumps({"stopped": True, **stats}), flush=True)
    sys.stdout.flush()

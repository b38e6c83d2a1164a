"""`cabletrack twin serve`: bad options get a clear error (exit 2) before anything is served."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app


@pytest.mark.parametrize("args, needle", [
    (["--cameras", "e-low,nope"], "unknown camera(s) ['nope']"),
    (["--canopen", "udp_multicast"], "--canopen must be INTERFACE:CHANNEL"),
    (["--speed", "0"], "--speed must be > 0"),
    (["--base-address", "10.0.0.2"], "loopback addresses only"),
    (["--start", "2026-06-21T12:00:00"], "no UTC offset"),
    (["--outage", "e-low:30"], "--outage must be CAMERA:START_S:DURATION_S"),
    (["--outage", "e-low:thirty:20"], "--outage must be CAMERA:START_S:DURATION_S"),
    (["--outage", "e-low:30:0"], "--outage must be CAMERA:START_S:DURATION_S"),
    (["--outage", "e-low:-1:5"], "--outage must be CAMERA:START_S:DURATION_S"),
    (["--outage", "nope:30:20"], "--outage: unknown camera 'nope'"),
    (["--cameras", "e-low,n-low", "--outage", "w-low:30:20"], "--outage: unknown camera 'w-low'"),
    (["--outage", "e-low:30:20", "--outage", "e-low:45:5"], "overlap"),
])
def test_bad_options_are_named(args, needle):
    r = CliRunner().invoke(app, ["twin", "serve", "--plant", "mosaic-30m", *args])
    assert r.exit_code == 2 and needle in r.output, r.output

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
])
def test_bad_options_are_named(args, needle):
    r = CliRunner().invoke(app, ["twin", "serve", "--plant", "mosaic-30m", *args])
    assert r.exit_code == 2 and needle in r.output, r.output

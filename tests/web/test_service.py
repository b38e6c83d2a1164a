"""`cabletrack run` with the page: a port in use is an error before anything starts (no telemetry
file, no server left behind); the [web] section is checked like the rest of run.toml."""

from __future__ import annotations

import socket

import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app
from cabletrack.runtime.config import RunConfigError, run_config_from_dict

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()


@pytest.mark.timeout(60)
def test_a_port_in_use_stops_the_run_before_it_starts(tmp_path):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    port = s.getsockname()[1]
    db = tmp_path / "run.db"
    try:
        r = runner.invoke(app, ["run", "--plant", "mosaic-30m", "--start", "2026-06-21T12:00:00Z", "--hours", "0.1",
                                "--telemetry", str(db), "--web-port", str(port)])
        assert r.exit_code == 2 and f"web.port = {port}: the port is in use" in " ".join(r.stderr.split())
        assert not db.exists()
    finally:
        s.close()
    probe = socket.socket()  # and nothing of the page was left listening: the port is free again
    probe.bind(("127.0.0.1", port))
    probe.close()


def test_the_web_section_is_checked():
    cfg = run_config_from_dict({"plant": "mosaic-30m", "web": {"port": 0, "users": "u.toml"}}, base_dir="/srv")
    assert cfg.web.host == "127.0.0.1" and cfg.web.enabled and cfg.web.users == "/srv/u.toml"
    with pytest.raises(RunConfigError, match="web.port"):
        run_config_from_dict({"plant": "mosaic-30m", "web": {"port": 70000}})
    with pytest.raises(RunConfigError, match="web.bind"):
        run_config_from_dict({"plant": "mosaic-30m", "web": {"bind": "0.0.0.0"}})

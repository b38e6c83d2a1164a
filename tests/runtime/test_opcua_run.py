"""`cabletrack run` with [opcua]: the server is up before the first cycle, and on SIGTERM a subscribed
client sees the safe state (STOW) before the server goes away; the service exits 0 and the port is free."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from asyncua import ua

import cabletrack
from cabletrack.runtime.opcua.client import Login, connect
from cabletrack.runtime.opcua.server import check_port
from cabletrack.runtime.opcua.space import NAMESPACE
from cabletrack.runtime.telemetry import read_cycles, read_events
from cabletrack.runtime.users import Users, write_users


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _watch(url, proc, seen):
    """Connect as soon as the server answers, subscribe to State, SIGTERM once TRACKING is seen,
    and collect the states until the server closes the session."""

    class Handler:
        def datachange_notification(self, node, val, data):
            seen.append(val)

    deadline = time.monotonic() + 90
    while True:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the OPC UA server did not come up"
        try:
            client = await connect(url, Login("vera", "viewer-pw1"), timeout_s=5)
            await client.connect()
            break
        except (OSError, asyncio.TimeoutError, ua.UaError):
            await asyncio.sleep(0.2)
    try:
        idx = await client.get_namespace_index(NAMESPACE)
        first = await client.get_node(ua.NodeId("Tracker.Cycle", idx)).read_data_value(raise_on_bad_status=False)
        sub = await client.create_subscription(20, Handler())
        await sub.subscribe_data_change(client.get_node(ua.NodeId("Tracker.State", idx)))
        while "TRACKING" not in seen:
            assert time.monotonic() < deadline, f"no TRACKING: {seen}"
            await asyncio.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        while proc.poll() is None and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        return first
    finally:
        try:
            await client.disconnect()
        except Exception:  # noqa: BLE001 - the server is gone: nothing to close
            pass


@pytest.mark.timeout(150)
def test_sigterm_stows_then_stops_the_server(tmp_path):
    db, port = tmp_path / "run.sqlite", free_port()
    write_users(Users([], "t").with_user("vera", "viewer", "viewer-pw1"), tmp_path / "users.toml")
    (tmp_path / "run.toml").write_text(
        'plant = "mosaic-30m"\nspeed = 5\nstart_utc = 2026-06-21T12:00:00Z\nend_utc = 2026-06-21T14:00:00Z\n'
        f'[rates]\nframe_rate_hz = 1.0\n[telemetry]\npath = "{db}"\n'
        f'[opcua]\nenabled = true\nport = {port}\nusers = "users.toml"\n[web]\nenabled = false\n')
    src = str(Path(cabletrack.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "cabletrack.cli.main", "run", "--config", str(tmp_path / "run.toml")],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: list[str] = []
    try:
        first = asyncio.run(_watch(f"opc.tcp://127.0.0.1:{port}/cabletrack/", proc, seen))
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, err
    assert "stopped: safe state" in out
    # the server answered before the first cycle was published (or, the client polling, at its first ones)
    assert first.StatusCode.name == "BadWaitingForInitialData" or first.Value.Value <= 2
    assert seen[-1] == "STOW", seen  # the safe state reached the client before the server stopped
    ev = read_events(db)
    assert ev.iloc[-1]["kind"] == "shutdown" and ev.iloc[-1]["to_state"] == "STOW"
    assert read_cycles(db)["state"].iloc[-1] == "STOW"
    check_port("127.0.0.1", port)  # free again: a restarted service can listen on it

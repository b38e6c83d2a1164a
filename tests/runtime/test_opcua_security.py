"""The OPC UA server with Basic256Sha256 Sign & Encrypt (real asyncua server and clients on
127.0.0.1, certificates made by `cabletrack opcua cert`): an untrusted client certificate is
refused, a trusted one with a password is let in and may command as its user's role; a NoSecurity
client and an anonymous one are refused; a port in use is a clear error before anything starts."""

from __future__ import annotations

import asyncio
import datetime as dt
import shutil
import socket
import threading

import numpy as np
import pytest
from asyncua import ua
from typer.testing import CliRunner

from cabletrack.cli.main import app
from cabletrack.runtime.opcua.client import Login, connect
from cabletrack.runtime.opcua.config import OpcuaConfig
from cabletrack.runtime.opcua.security import UsersManager
from cabletrack.runtime.opcua.server import OpcuaError, OpcuaServer
from cabletrack.runtime.opcua.space import NAMESPACE
from cabletrack.runtime.operator import OperatorChannel
from cabletrack.runtime.states import Command
from cabletrack.runtime.status import Snapshot, StatusBoard
from cabletrack.runtime.users import Users, may_command, write_users

T0 = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cert(out, name, *extra):
    r = CliRunner().invoke(app, ["opcua", "cert", "--out", str(out), "--name", name, "--json", *extra])
    assert r.exit_code == 0, r.output
    return out / f"{name}-cert.der", out / f"{name}-key.pem"


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("opcua-pki")
    pki, trusted, clients = tmp / "pki", tmp / "pki" / "trusted", tmp / "clients"
    trusted.mkdir(parents=True)
    server_cert, server_key = cert(pki, "server", "--host", "localhost")
    good = cert(clients, "scada", "--client")
    bad = cert(clients, "intruder", "--client")
    shutil.copy(good[0], trusted / good[0].name)
    users = Users([], "t").with_user("otto", "operator", "operator-pw")
    write_users(users, tmp / "users.toml")
    cfg = OpcuaConfig(enabled=True, port=free_port(), security="basic256sha256", users=str(tmp / "users.toml"),
                      certificate=str(server_cert), private_key=str(server_key), trusted_clients=str(trusted))
    board, operator = StatusBoard(), OperatorChannel()
    board.publish(Snapshot(cycle=7, time=T0, state="TRACKING", target_T_W_R=np.eye(4)))
    server = OpcuaServer(cfg, operator=operator, status=board, cables=["c1"], cameras=[]).start()
    try:
        yield {"server": server, "operator": operator, "good": good, "bad": bad, "server_cert": server_cert,
               "cfg": cfg, "board": board}
    finally:
        server.stop()


async def _state_and_stow(url, login):
    async with await connect(url, login) as c:
        idx = await c.get_namespace_index(NAMESPACE)
        state = await c.get_node(ua.NodeId("Tracker.State", idx)).read_value()
        cycle = await c.get_node(ua.NodeId("Tracker.Cycle", idx)).read_value()
        res = await c.get_node(ua.NodeId("Tracker", idx)).call_method(ua.NodeId("Tracker.Stow", idx))
        return state, cycle, res


@pytest.mark.timeout(90)
def test_a_trusted_certificate_with_a_password_is_let_in(secure):
    good, url = secure["good"], secure["server"].endpoint
    login = Login("otto", "operator-pw", str(good[0]), str(good[1]), str(secure["server_cert"]))
    state, cycle, (request_id, _) = asyncio.run(_state_and_stow(url, login))
    assert (state, cycle) == ("TRACKING", 7)  # the published snapshot
    req = secure["operator"].take()
    assert (req.id, req.command, req.user, req.source) == (request_id, Command.STOW, "otto", "opcua")


@pytest.mark.timeout(60)
def test_an_untrusted_certificate_is_refused(secure):
    bad, url = secure["bad"], secure["server"].endpoint
    login = Login("otto", "operator-pw", str(bad[0]), str(bad[1]), str(secure["server_cert"]))
    with pytest.raises(ua.uaerrors.BadCertificateUntrusted):
        asyncio.run(_state_and_stow(url, login))
    assert secure["operator"].pending() == 0


@pytest.mark.timeout(60)
def test_no_security_and_anonymous_are_refused(secure):
    good, url = secure["good"], secure["server"].endpoint
    with pytest.raises(ua.UaError, match="No matching endpoints"):
        asyncio.run(_state_and_stow(url, Login("otto", "operator-pw")))
    with pytest.raises(ua.uaerrors.BadIdentityTokenRejected):
        asyncio.run(_state_and_stow(url, Login(None, None, str(good[0]), str(good[1]), str(secure["server_cert"]))))
    assert secure["operator"].pending() == 0


@pytest.mark.timeout(60)
def test_a_port_in_use_is_a_clear_error_and_nothing_starts(secure):
    before = {t.name for t in threading.enumerate()}
    other = OpcuaServer(secure["cfg"], operator=OperatorChannel(), status=secure["board"])
    with pytest.raises(OpcuaError, match=f"cannot listen on 127.0.0.1:{secure['cfg'].port}"):
        other.start()
    assert {t.name for t in threading.enumerate()} == before


@pytest.mark.timeout(30)
def test_bad_settings_are_named_before_the_start(tmp_path):
    board, op = StatusBoard(), OperatorChannel()
    cfg = OpcuaConfig(enabled=True, port=free_port(), users=str(tmp_path / "missing.toml"))
    with pytest.raises(OpcuaError, match="missing.toml does not exist"):
        OpcuaServer(cfg, operator=op, status=board).start()
    write_users(Users([], "t").with_user("otto", "operator", "operator-pw"), tmp_path / "u.toml")
    cfg = OpcuaConfig(enabled=True, port=free_port(), users=str(tmp_path / "u.toml"), security="basic256sha256",
                      certificate=str(tmp_path / "nope.der"))
    with pytest.raises(OpcuaError, match="opcua.certificate = .*nope.der.*cabletrack opcua cert"):
        OpcuaServer(cfg, operator=op, status=board).start()
    with pytest.raises(ValueError, match="opcua.users"):
        OpcuaConfig(enabled=True)


def test_anonymous_when_allowed_reads_and_commands_nothing():
    users = Users([], "t").with_user("vera", "viewer", "viewer-pw1")
    assert UsersManager(users).get_user(None) is None  # refused by default
    anon = UsersManager(users, allow_anonymous=True).get_user(None)
    assert anon is not None and anon.cabletrack_role is None
    assert not any(may_command(anon.cabletrack_role, c) for c in Command)  # not even an emergency stop
    vera = UsersManager(users).get_user(None, "vera", b"viewer-pw1")
    assert vera.name == "vera" and vera.cabletrack_role == "viewer"
    assert UsersManager(users).get_user(None, "vera", "wrong-password") is None


@pytest.mark.timeout(120)
def test_cabletrack_run_with_the_port_in_use_fails_before_anything_starts(secure, tmp_path):
    """The service's own path (cabletrack run with [opcua]): a clear error, exit 2, no telemetry file."""
    db = tmp_path / "run.sqlite"
    users = tmp_path / "users.toml"
    write_users(Users([], "t").with_user("otto", "operator", "operator-pw"), users)
    cfg = tmp_path / "run.toml"
    cfg.write_text(f'plant = "mosaic-30m"\nspeed = "max"\nstart_utc = 2026-06-21T12:00:00Z\n'
                   f'end_utc = 2026-06-21T12:10:00Z\n[telemetry]\npath = "{db}"\n'
                   f'[opcua]\nenabled = true\nport = {secure["cfg"].port}\nusers = "users.toml"\n[web]\nenabled = false\n')
    r = CliRunner().invoke(app, ["run", "--config", str(cfg)])
    assert r.exit_code == 2
    assert f"cannot listen on 127.0.0.1:{secure['cfg'].port}" in " ".join(r.output.split())
    assert not db.exists()

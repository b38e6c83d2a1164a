"""The page's server over real HTTP and WebSocket connections (uvicorn on 127.0.0.1, a real status
board and operator channel): logins against the users file, the rule for commands enforced by the
server, the CSRF token and the origin check, a port in use, and the live stream's rows against the
snapshots they came from."""

from __future__ import annotations

import asyncio
import datetime as _dt
import json
import socket
import urllib.error
import urllib.request

import numpy as np
import pytest

from cabletrack.plant import load_plant
from cabletrack.runtime.operator import OperatorChannel
from cabletrack.runtime.states import Command, Event
from cabletrack.runtime.status import Snapshot, StatusBoard
from cabletrack.runtime.users import Users
from cabletrack.web.app import make_app
from cabletrack.web.live import LiveFeed
from cabletrack.web.scene import scene_dict
from cabletrack.web.server import WebError, WebServer


@pytest.fixture(scope="module")
def plant():
    return load_plant("mosaic-30m")


@pytest.fixture(scope="module")
def served(plant):
    users = Users([], "t").with_user("olga", "operator", "operator-pass").with_user("vic", "viewer", "viewer-pass")
    board, channel = StatusBoard(), OperatorChannel()
    feed = LiveFeed(board, plant)
    server = WebServer(make_app(scene_dict(plant), users=users, operator=channel, feed=feed), "127.0.0.1", 0).start()
    feed.start()
    try:
        yield server, board, channel
    finally:
        feed.stop()
        server.stop()


def _req(url, body=None, headers=None, cookie=None):
    h = {"Content-Type": "application/json", **(headers or {})}
    if cookie:
        h["Cookie"] = cookie
    r = urllib.request.Request(url, data=None if body is None else json.dumps(body).encode(), headers=h,
                               method="GET" if body is None else "POST")
    try:
        with urllib.request.urlopen(r, timeout=10) as resp:
            return resp.status, json.loads(resp.read() or b"{}"), resp.headers
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read() or b"{}"), err.headers


def _login(server, name, password):
    status, data, headers = _req(server.url + "api/login", {"name": name, "password": password})
    assert status == 200, data
    set_cookie = headers["Set-Cookie"]
    assert "HttpOnly" in set_cookie and "SameSite=strict" in set_cookie.replace("Strict", "strict")
    return set_cookie.split(";")[0], data["csrf"]


@pytest.mark.timeout(30)
def test_commands_are_checked_by_the_server(served):
    server, _, channel = served
    cmd = server.url + "api/command"
    assert _req(cmd, {"command": "stow"})[0] == 401  # no session
    assert _req(server.url + "api/login", {"name": "olga", "password": "wrong-pass"})[0] == 401
    vic, vic_csrf = _login(server, "vic", "viewer-pass")
    assert _req(cmd, {"command": "stow"}, {"X-CSRF-Token": vic_csrf}, vic)[0] == 403  # a viewer's Stow
    olga, csrf = _login(server, "olga", "operator-pass")
    assert _req(cmd, {"command": "stow"}, {}, olga)[0] == 403  # no CSRF token
    assert _req(cmd, {"command": "stow"}, {"X-CSRF-Token": vic_csrf}, olga)[0] == 403  # another session's token
    assert _req(cmd, {"command": "stow"}, {"X-CSRF-Token": csrf, "Origin": "http://evil.example"}, olga)[0] == 403
    assert _req(cmd, {"command": "launch"}, {"X-CSRF-Token": csrf}, olga)[0] == 400
    assert channel.take() is None  # nothing refused reached the service
    status, data, _ = _req(cmd, {"command": "stow"}, {"X-CSRF-Token": csrf, "Origin": server.url.rstrip("/")}, olga)
    assert status == 202 and data["user"] == "olga"
    assert _req(cmd, {"command": "estop"}, {"X-CSRF-Token": vic_csrf}, vic)[0] == 202  # anyone may stop the machine
    a, b = channel.take(), channel.take()
    assert (a.command, a.user, a.source) == (Command.STOW, "olga", "web") and a.id == data["id"]
    assert (b.command, b.user) == (Command.ESTOP, "vic") and channel.take() is None
    assert _req(server.url + "api/logout", {}, {}, olga)[0] == 200
    assert _req(cmd, {"command": "stow"}, {"X-CSRF-Token": csrf}, olga)[0] == 401  # the session is over


@pytest.mark.timeout(30)
def test_a_port_in_use_is_a_clear_error(plant):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    try:
        with pytest.raises(WebError, match=f"web.port = {s.getsockname()[1]}: the port is in use"):
            WebServer(make_app(scene_dict(plant), history={}), "127.0.0.1", s.getsockname()[1])
    finally:
        s.close()


@pytest.mark.timeout(30)
def test_the_stream_carries_each_snapshot(served, plant):
    import websockets
    from cabletrack.control.safety import stow_pose
    from cabletrack.geometry.transforms import R_from_quat_xyzw

    server, board, _ = served
    T = stow_pose(plant)
    T[:3, 3] += [0.31, -0.2, 1.5]
    cov = np.diag([1e-6, 1e-6, 1e-6, 4e-6, 9e-6, 1e-6])
    t = _dt.datetime(2026, 6, 21, 12, 0, tzinfo=_dt.timezone.utc)
    snap = Snapshot(cycle=7, time=t, state="TRACKING", target_T_W_R=T, measured_T_W_R=T, measured_valid=True,
                    covariance=cov, position_error_m=0.0, axis_error_rad=0.0, tensions_n=np.arange(8) * 100.0 + 900)
    html = "<script>alert(1)</script>"

    async def go():
        async with websockets.connect(server.url.replace("http", "ws") + "ws") as ws:
            first = json.loads(await ws.recv())
            assert first["type"] == "history"
            board.publish(snap, [Event(t, "note", "TRACKING", "TRACKING", html)])
            while True:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if msg["type"] == "cycle":
                    return msg

    msg = asyncio.run(go())
    row = msg["row"]
    assert row["cycle"] == 7 and row["t"] == t.timestamp() and row["tensions_n"] == list(np.arange(8) * 100.0 + 900)
    p = np.array(row["measured"])
    assert np.allclose(p[:3], T[:3, 3], atol=1e-6) and np.allclose(R_from_quat_xyzw(p[3:]), T[:3, :3], atol=1e-5)
    assert abs(row["sigma_m"] - np.sqrt(4e-6 + 9e-6 + 1e-6)) < 1e-9
    radii = sorted(msg["uncertainty"][:3])
    assert np.allclose(radii, [1e-3, 2e-3, 3e-3], atol=1e-6)  # the covariance's position block, 1 sigma
    assert msg["events"][0]["reason"] == html  # data stays data: the page writes it as text
    shapes = np.array(msg["cables"])
    A = plant.attachment_points_m @ T[:3, :3].T + T[:3, 3]
    assert shapes.shape[0] == len(plant.cables) and np.allclose(shapes[:, -1], A, atol=2e-3)

"""The OPC UA server's timing: its start-up, a cycle's snapshot from the status board's publish to
a subscribed client's notification (against the board's own wake-up of a waiting thread, the
baseline, in the same run), a login (scrypt) and a method call's round trip.

A snapshot the size of mosaic-30m's (8 cables, 8 cameras, 13 watchdogs) is published 60 times,
10 a second (faster than any control period); the client subscribes to ``Tracker.Cycle`` with a
publishing interval of 10 ms. Everything on 127.0.0.1.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import socket
import threading
import time

import numpy as np

N, RATE_HZ = 60, 10.0


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _snapshot(k: int):
    from cabletrack.runtime.states import Action, Health
    from cabletrack.runtime.status import CameraStatus, Snapshot

    t = dt.datetime(2026, 6, 21, 12, tzinfo=dt.timezone.utc) + dt.timedelta(seconds=5 * k)
    T = np.eye(4)
    T[:3, 3] = [0.0, 3.0, 6.0 + 1e-3 * k]
    cams = tuple(CameraStatus(f"cam-{i}", frames=50 * k, last_frame=t, frame_rate_hz=10.0, n_blobs=16) for i in range(8))
    health = tuple(Health(f"camera cam-{i}", True, Action.HOLD) for i in range(8)) + tuple(
        Health(n, True, a) for n, a in (("pose", Action.STOW), ("drives", Action.ESTOP), ("cycle", Action.HOLD),
                                        ("wind", Action.STOW)))
    return Snapshot(cycle=k, time=t, state="TRACKING", state_since=t, target_T_W_R=T, measured_T_W_R=T,
                    measured_valid=True, covariance=np.eye(6) * 1e-6, position_error_m=1e-3, axis_error_rad=1e-4,
                    commands_m=np.full(8, 20.0), drum_angles_rad=np.full(8, 100.0), tensions_n=np.full(8, 2000.0),
                    tension_bounds_n=(500.0, 30000.0), wind_m_s=3.0, wind_direction_deg=200.0,
                    latency_s={s: 0.01 for s in ("frames", "grouping", "pose", "state", "control", "drives", "cycle",
                                                 "telemetry")}, health=health, cameras=cams)


def _pct(a) -> dict:
    a = 1e3 * np.asarray(a)
    return {"p50_ms": round(float(np.median(a)), 2), "p95_ms": round(float(np.percentile(a, 95)), 2),
            "max_ms": round(float(a.max()), 2)}


def run() -> dict:
    from asyncua import ua

    from cabletrack.runtime.opcua.client import Login, connect
    from cabletrack.runtime.opcua.config import OpcuaConfig
    from cabletrack.runtime.opcua.server import OpcuaServer
    from cabletrack.runtime.opcua.space import NAMESPACE
    from cabletrack.runtime.operator import OperatorChannel
    from cabletrack.runtime.status import StatusBoard
    from cabletrack.runtime.users import Users

    users = Users([], "bench").with_user("otto", "operator", "operator-pw")
    board, operator = StatusBoard(), OperatorChannel()
    cfg = OpcuaConfig(enabled=True, port=_port(), users="<in memory>")
    server = OpcuaServer(cfg, operator=operator, status=board, cables=[f"c{i}" for i in range(8)],
                         cameras=[f"cam-{i}" for i in range(8)], users=users)
    snaps = [_snapshot(k) for k in range(1, N + 1)]
    published: dict[int, float] = {}
    woke: dict[int, float] = {}
    notified: dict[int, float] = {}

    def waiter():  # the baseline: a thread woken by the board itself
        v = 0
        while len(woke) < N:
            v, s = board.wait_newer(v, 1.0)
            if s is not None and s.cycle not in woke:
                woke[s.cycle] = time.perf_counter()

    class Handler:
        def datachange_notification(self, node, val, data):
            if isinstance(val, int) and val not in notified:
                notified[val] = time.perf_counter()

    async def client():
        t0 = time.perf_counter()
        async with await connect(server.endpoint, Login("otto", "operator-pw")) as c:
            login_s = time.perf_counter() - t0
            idx = await c.get_namespace_index(NAMESPACE)
            sub = await c.create_subscription(10, Handler())
            await sub.subscribe_data_change(c.get_node(ua.NodeId("Tracker.Cycle", idx)))
            th = threading.Thread(target=waiter, daemon=True)
            th.start()
            await asyncio.sleep(0.3)
            for s in snaps:
                published[s.cycle] = time.perf_counter()
                board.publish(s)
                await asyncio.sleep(1.0 / RATE_HZ)
            await asyncio.sleep(0.5)
            tracker = c.get_node(ua.NodeId("Tracker", idx))
            calls = []
            for _ in range(20):
                t1 = time.perf_counter()
                await tracker.call_method(ua.NodeId("Tracker.Hold", idx))
                calls.append(time.perf_counter() - t1)
            th.join(5)
            return login_s, calls

    t0 = time.perf_counter()
    server.start()
    start_s = time.perf_counter() - t0
    try:
        login_s, calls = asyncio.run(client())
    finally:
        server.stop()
    opc = [notified[k] - published[k] for k in published if k in notified]
    base = [woke[k] - published[k] for k in published if k in woke]
    return {"snapshots": N, "rate_hz": RATE_HZ, "start_up_s": round(start_s, 3), "login_s": round(login_s, 3),
            "publish_to_notification": {**_pct(opc), "received": len(opc)},
            "baseline_publish_to_thread_wakeup": {**_pct(base), "received": len(base)},
            "method_call_round_trip": _pct(calls)}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))

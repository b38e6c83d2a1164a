"""The OPC UA server inside a running cycle on the twin (real asyncua server and clients on 127.0.0.1):
logins (anonymous and a wrong password refused), the roles (a viewer cannot stow, an operator can and
the cycle stows; an emergency stop by a viewer is obeyed, its reset needs an operator), a subscribed
client sees the state change within one cycle (the latency is measured), and what the server
publishes is the telemetry row of the same cycle."""

from __future__ import annotations

import asyncio
import datetime as dt
import math
import socket
import threading
import time

import numpy as np
import pytest
from asyncua import ua
from typer.testing import CliRunner

from cabletrack.geometry.transforms import R_from_quat_xyzw
from cabletrack.runtime.backends import make_clock
from cabletrack.runtime.config import default_config, resolve
from cabletrack.runtime.cycle import Backends, Cycle
from cabletrack.runtime.opcua.client import Login, connect
from cabletrack.runtime.opcua.config import OpcuaConfig
from cabletrack.runtime.opcua.server import start_for_run
from cabletrack.runtime.opcua.space import METHODS, NAMESPACE, VARIABLES
from cabletrack.runtime.operator import OperatorChannel
from cabletrack.runtime.status import StatusBoard
from cabletrack.runtime.telemetry import TelemetryWriter, read_cycles, read_events
from cabletrack.runtime.twin import twin_backends
from cabletrack.runtime.users import Users, write_users
from cabletrack.sun.position import sun_vector_from_angles

START = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
SPEED = 5.0  # a 5 s control period every 1 s of wall time
OTTO, VERA = Login("otto", "operator-pw"), Login("vera", "viewer-pw1")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class TimedBoard(StatusBoard):
    """The status board, noting when each cycle was published (the latency's start)."""

    def __init__(self):
        super().__init__()
        self.published: dict[int, tuple[float, str]] = {}
        self.snapshots: dict = {}

    def publish(self, snapshot, events=()):
        v = super().publish(snapshot, events)
        self.published[snapshot.cycle] = (time.perf_counter(), snapshot.state)
        self.snapshots[snapshot.cycle] = snapshot
        return v


class Service:
    def __init__(self, tmp):
        users = Users([], "t").with_user("otto", "operator", OTTO.password).with_user("vera", "viewer", VERA.password)
        write_users(users, tmp / "users.toml")
        cfg = default_config("mosaic-30m", "twin", start_utc=START, end_utc=START + dt.timedelta(hours=2), speed=SPEED)
        cfg = cfg.model_copy(update={
            "rates": cfg.rates.model_copy(update={"frame_rate_hz": 1.0}),
            "states": cfg.states.model_copy(update={"safe_state": "HOLD"}),
            "opcua": OpcuaConfig(enabled=True, port=free_port(), users=str(tmp / "users.toml"))})
        cfg, plant = resolve(cfg)
        self.period_wall_s = cfg.rates.control_period_s / SPEED
        clock = make_clock(cfg.speed, cfg.start_utc)
        self.frames, self.drives, weather, world = twin_backends(cfg, plant, clock, seed=0)
        self.db = tmp / "run.sqlite"
        self.board, self.operator = TimedBoard(), OperatorChannel()
        self.server = start_for_run(cfg, self.operator, self.board, cables=self.drives.cables)
        self.url = self.server.endpoint
        self.stop = threading.Event()
        backends = Backends(self.frames, self.drives, weather, clock, world.truth)
        self.thread = threading.Thread(target=self._run, args=(cfg, plant, backends), name="cycle", daemon=True)
        self.thread.start()
        self.wait_cycles(2)

    def _run(self, cfg, plant, backends):
        writer = TelemetryWriter(self.db, cables=self.drives.cables)  # SQLite: in the cycle's thread
        try:
            self.cycle = Cycle(cfg, plant, backends, writer, operator=self.operator, status=self.board)
            if not self.stop.is_set():
                self.cycle.run()
        finally:
            writer.close()

    def wait_cycles(self, n: int, timeout_s: float = 30.0) -> None:
        v0 = self.board.version
        t0 = time.monotonic()
        while self.board.version < v0 + n:
            assert self.thread.is_alive(), "the cycle ended"
            assert time.monotonic() - t0 < timeout_s, "the cycle stopped publishing"
            self.board.wait_newer(self.board.version, 0.5)

    def close(self):
        self.stop.set()
        if getattr(self, "cycle", None) is not None:
            self.cycle.request_stop("test over")
        self.thread.join(30)
        self.server.stop()
        self.frames.close()
        self.drives.close()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    s = Service.__new__(Service)
    try:
        s.__init__(tmp_path_factory.mktemp("opcua"))
        yield s
    finally:
        if hasattr(s, "thread"):
            s.close()
        elif hasattr(s, "server"):
            s.server.stop()


def run(coro):
    return asyncio.run(coro)


async def _nodes(c, *paths):
    idx = await c.get_namespace_index(NAMESPACE)
    return idx, [c.get_node(ua.NodeId(f"Tracker.{p}", idx)) for p in paths]


async def _call(url, login, method):
    async with await connect(url, login) as c:
        idx, _ = await _nodes(c)
        return await c.get_node(ua.NodeId("Tracker", idx)).call_method(ua.NodeId(f"Tracker.{method}", idx))


async def _state(url, login=VERA):
    async with await connect(url, login) as c:
        _, (n,) = await _nodes(c, "State")
        return await n.read_value()


PATHS = ["Cycle", "Time", "State", "Target.Position", "Target.Axis", "Target.Azimuth", "Target.Elevation",
         "Measured.Valid", "Measured.Position", "Measured.Axis", "Measured.Azimuth", "Measured.Elevation",
         "Measured.Covariance", "Measured.PositionSigma", "Cables.Commands", "Cables.DrumAngles", "Cables.Tensions",
         "Cables.TensionMin", "Cables.TensionMax", "Cables.Names",
         "Latency.Frames", "Latency.Pose", "Latency.Cycle", "Latency.Telemetry",
         "StateReason", "Wind.Speed", "Wind.Direction", "Health.pose.Ok", "Health.drives.Action", "Cameras.n-low.Frames",
         "Cameras.n-low.Ok"]


@pytest.mark.timeout(120)
def test_published_values_equal_the_telemetry_row(service):
    async def read_all():
        async with await connect(service.url, VERA) as c:
            _, nodes = await _nodes(c, *PATHS)
            # one Read request: the server writes a cycle without yielding, so one cycle's values
            res = await c.uaclient.read_attributes([n.nodeid for n in nodes], ua.AttributeIds.Value)
            return dict(zip(PATHS, res))

    dv = run(read_all())
    k = dv["Cycle"].Value.Value
    service.wait_cycles(1)  # the row is committed before its snapshot is published; wait anyway
    row = read_cycles(service.db).set_index("cycle").loc[k]
    val = {p: d.Value.Value for p, d in dv.items()}
    assert val["State"] == row["state"]
    assert val["Time"].replace(tzinfo=dt.timezone.utc) == row["time_utc"].to_pydatetime()
    assert dv["State"].SourceTimestamp.replace(tzinfo=dt.timezone.utc) == row["time_utc"].to_pydatetime()
    for kind in ("target", "measured"):
        p = np.array([row[f"{kind}_{c}_m"] for c in "xyz"])
        axis = R_from_quat_xyzw(np.array([row[f"{kind}_{c}"] for c in ("qx", "qy", "qz", "qw")]))[:, 2]
        name = kind.capitalize()
        np.testing.assert_allclose(val[f"{name}.Position"], p, atol=1e-12)
        np.testing.assert_allclose(val[f"{name}.Axis"], axis, atol=1e-9)
        # azimuth east of north, elevation above the horizon: sun.position's convention, independently
        az, el = math.radians(val[f"{name}.Azimuth"]), math.radians(val[f"{name}.Elevation"])
        np.testing.assert_allclose(sun_vector_from_angles(az, el), axis, atol=1e-9)
    assert val["Measured.Valid"] is bool(row["measured_valid"]) is True
    cov = np.asarray(row["measured_covariance"], float)
    np.testing.assert_allclose(np.asarray(val["Measured.Covariance"]), cov, rtol=1e-12)
    assert val["Measured.PositionSigma"] == pytest.approx(math.sqrt(np.trace(cov[3:, 3:])), rel=1e-12)
    for path, col in (("Cables.Commands", "commands_m"), ("Cables.DrumAngles", "drum_angles_rad"),
                      ("Cables.Tensions", "tensions_n")):
        if row[col] is None:
            assert dv[path].StatusCode.name == "BadNoData"
        else:
            np.testing.assert_allclose(val[path], np.asarray(row[col], float), rtol=1e-12)
    assert val["Cables.Names"] == list(service.drives.cables)
    assert val["Cables.TensionMin"] < min(val["Cables.Tensions"]) and max(val["Cables.Tensions"]) < val["Cables.TensionMax"]
    for stage in ("frames", "pose", "cycle", "telemetry"):
        assert val[f"Latency.{stage.capitalize()}"] == pytest.approx(row["latency_s"][stage], rel=1e-12)
    # what the telemetry row does not hold: the snapshot the cycle published
    snap = service.board.snapshots[k]
    assert val["StateReason"] == snap.state_reason
    assert (val["Wind.Speed"], val["Wind.Direction"]) == (snap.wind_m_s, snap.wind_direction_deg)
    health = {h.name: h for h in snap.health}
    assert val["Health.pose.Ok"] is health["pose"].ok and val["Health.drives.Action"] == "ESTOP"
    cam = {c.name: c for c in snap.cameras}["n-low"]
    assert (val["Cameras.n-low.Frames"], val["Cameras.n-low.Ok"]) == (cam.frames, cam.ok) and cam.frames > 0


@pytest.mark.timeout(60)
def test_anonymous_and_a_wrong_password_are_refused(service):
    with pytest.raises(ua.uaerrors.BadIdentityTokenRejected):
        run(_state(service.url, Login()))
    with pytest.raises(ua.uaerrors.BadUserAccessDenied):
        run(_state(service.url, Login("otto", "not-the-password")))
    with pytest.raises(ua.uaerrors.BadUserAccessDenied):
        run(_state(service.url, Login("mallory", "operator-pw")))


@pytest.mark.timeout(60)
def test_nobody_writes_a_variable(service):
    async def write():
        async with await connect(service.url, OTTO) as c:
            _, (state,) = await _nodes(c, "State")
            await state.write_value(ua.DataValue(ua.Variant("STOW", ua.VariantType.String)))

    with pytest.raises(ua.uaerrors.BadUserAccessDenied):  # an operator commands through the methods only
        run(write())


@pytest.mark.timeout(60)
def test_a_viewer_cannot_stow(service):
    before = service.operator.pending()
    with pytest.raises(ua.uaerrors.BadUserAccessDenied):
        run(_call(service.url, VERA, "Stow"))
    assert service.operator.pending() == before  # the server refused it: nothing reached the cycle
    service.wait_cycles(2)
    ev = read_events(service.db)
    assert not ev["reason"].str.contains("stow by vera").any()


@pytest.mark.timeout(60)
def test_an_operator_stows_and_a_subscriber_sees_it_within_one_cycle(service):
    seen: list[tuple[float, str, int]] = []
    events: list = []

    class Handler:
        def datachange_notification(self, node, val, data):
            seen.append((time.perf_counter(), val, 0))

        def event_notification(self, event):
            events.append(event)

    async def scenario():
        async with await connect(service.url, VERA) as viewer:
            idx, (state,) = await _nodes(viewer, "State")
            sub = await viewer.create_subscription(20, Handler())
            await sub.subscribe_data_change(state)
            tracker = viewer.get_node(ua.NodeId("Tracker", idx))
            evtype = await viewer.nodes.base_event_type.get_child(f"{idx}:TrackerEventType")
            await sub.subscribe_events(tracker, evtype)
            await asyncio.sleep(0.2)
            res = await _call(service.url, OTTO, "Stow")
            t0 = time.perf_counter()
            while not any(v == "STOW" for _, v, _ in seen) and time.perf_counter() - t0 < 10 * service.period_wall_s:
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.3)
            await sub.delete()
            return res

    request_id, status = run(scenario())
    assert "stow by otto via opcua" in status
    t_seen = next(t for t, v, _ in seen if v == "STOW")
    k, (t_pub, _) = min((k, p) for k, p in service.board.published.items() if p[1] == "STOW")
    latency = t_seen - t_pub
    print(f"OPC UA state change: published -> client notified in {latency * 1e3:.1f} ms "
          f"(one cycle: {service.period_wall_s * 1e3:.0f} ms)")
    assert 0 < latency < service.period_wall_s
    # the cycle took the request (a command event naming who), then stowed
    ev = read_events(service.db)
    cmd = ev[(ev["kind"] == "command") & ev["reason"].str.contains("stow by otto via opcua")]
    assert len(cmd) == 1
    after = ev[ev.index > cmd.index[0]]
    first = after[after["kind"] == "transition"].iloc[0]
    assert first["to_state"] == "STOW" and first["reason"] == "operator" and first["cycle"] == k
    # the OPC UA event of that transition
    tr = [e for e in events if getattr(e, "Kind", None) == "transition" and e.ToState == "STOW"]
    assert tr and tr[0].Reason == "operator" and tr[0].Cycle == k


@pytest.mark.timeout(60)
def test_a_viewers_emergency_stop_is_obeyed_and_only_an_operator_resets(service):
    run(_call(service.url, VERA, "EStop"))
    service.wait_cycles(2)
    assert run(_state(service.url)) == "ESTOP"
    with pytest.raises(ua.uaerrors.BadUserAccessDenied):
        run(_call(service.url, VERA, "ResetEStop"))
    run(_call(service.url, OTTO, "ResetEStop"))
    service.wait_cycles(2)
    assert run(_state(service.url)) == "IDLE"
    ev = read_events(service.db)
    tr = ev[ev["kind"] == "transition"]
    assert ("ESTOP", "operator emergency stop") in set(zip(tr["to_state"], tr["reason"]))
    assert ev["reason"].str.contains("estop by vera via opcua").any()
    assert ev["reason"].str.contains("reset by otto via opcua").any()


@pytest.mark.timeout(60)
def test_the_commissioning_cli_reads_the_running_server(service):
    from cabletrack.cli.main import app

    import json

    r = CliRunner().invoke(app, ["opcua", "read", service.url, "State", "Cycle", "Wind.Speed", "--user", "vera",
                                 "--password-stdin", "--json"], input=VERA.password + "\n")
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)
    assert got["State"] == service.board.latest().state or got["Cycle"] < service.board.latest().cycle
    assert got["Wind.Speed"] >= 0
    r = CliRunner().invoke(app, ["opcua", "call", service.url, "Stow", "--user", "vera", "--password-stdin"],
                           input=VERA.password + "\n")
    assert r.exit_code == 1 and "BadUserAccessDenied" in r.output
    r = CliRunner().invoke(app, ["opcua", "browse", service.url, "--user", "vera", "--password-stdin", "--json"],
                           input=VERA.password + "\n")
    assert r.exit_code == 0, r.output
    rows = {x["path"]: x for x in json.loads(r.stdout)}
    # every variable of the table, with its engineering unit as the server carries it (EUInformation)
    for var in VARIABLES:
        assert rows[var.path]["unit"] == var.unit, var.path
    assert {p for p, x in rows.items() if x["class"] == "Method"} == {m[0] for m in METHODS}
    assert rows["Health.camera n-low.Ok"]["value"] in (True, False)

"""The CANopen winch drives against real CANopen nodes: the twin's drives (``serve_twin_drives``,
one ``canopen.LocalNode`` per winch) in a separate process, the master (``CiA402Drives``) here, on a
real python-can bus: ``serial`` over a socat PTY pair (no network at all). NMT and the CiA 402 walk
(statuswords as CiA 402 defines them), a move whose counts round-trip to metres, limits refused,
the PDO traffic counted on both sides, and in a running Cycle: a lost heartbeat and an EMCY fault
give ESTOP, the operator's reset brings the drives back and the cycle to IDLE."""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cabletrack.plant import load_plant
from cabletrack.runtime.backends import Drives, SourceClock
from cabletrack.runtime.canopen import CanopenConfig, CiA402Drives, DriveResetChannel
from cabletrack.runtime.canopen.cia402 import DriveState, state_from_statusword
from cabletrack.runtime.canopen.od import FAULT_INJECT, HEARTBEAT_SILENCE, RPDO_COUNT

START = dt.datetime(2026, 6, 21, 12, 0, tzinfo=dt.timezone.utc)
SRC = Path(__file__).resolve().parents[2] / "src"


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.terminate()  # by its PID
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


@pytest.fixture(scope="module")
def bus(tmp_path_factory):
    """A serial CAN bus over a PTY pair and the twin's drives of mosaic-30m on its far end (a process)."""
    d = tmp_path_factory.mktemp("canbus")
    socat = subprocess.Popen(["socat", f"PTY,link={d}/ttyDRV,raw,echo=0", f"PTY,link={d}/ttyMST,raw,echo=0"])
    twin = None
    try:
        t0 = time.monotonic()
        while not ((d / "ttyDRV").exists() and (d / "ttyMST").exists()):
            assert time.monotonic() - t0 < 10, "socat made no PTY pair"
            time.sleep(0.02)
        env = dict(os.environ, PYTHONPATH=str(SRC))
        twin = subprocess.Popen([sys.executable, "-m", "cabletrack.runtime.canopen.twin", "--plant", "mosaic-30m",
                                 "--interface", "serial", "--channel", str(d / "ttyDRV"), "--start", START.isoformat(),
                                 "--hours", "3"], stdout=subprocess.PIPE, env=env, text=True)
        ready, _, _ = select.select([twin.stdout], [], [], 60)
        assert ready, "the twin's drives did not come up within 60 s"
        line = json.loads(twin.stdout.readline())
        assert line["ready"]
        yield {"channel": str(d / "ttyMST"), "node_ids": line["node_ids"], "twin": twin}
    finally:
        if twin is not None:
            _stop(twin)
        _stop(socat)


@pytest.fixture(scope="module")
def plant():
    return load_plant("mosaic-30m")


@pytest.fixture(scope="module")
def clock():
    """One clock for the module: the twin's drives move in the run's time (a step back would cut
    the next move to the 0.1 s minimum)."""
    return SourceClock(START)


def config(bus, **kw) -> CanopenConfig:
    # a heartbeat consumer time with room for a loaded machine (the default 300 ms is three heartbeats)
    return CanopenConfig(**{"interface": "serial", "channel": bus["channel"], "heartbeat_timeout_ms": 1000, **kw})


@pytest.fixture
def master(bus, plant, clock):
    m = CiA402Drives(config(bus), plant, clock)
    try:
        yield m
    finally:
        m.close()


def twin_object(node, index: int, value: int | None = None, size: int = 4) -> int | None:
    """Read or write one of the twin's own objects (not in the master's dictionary) by SDO."""
    if value is None:
        return int.from_bytes(node.sdo.upload(index, 0), "little")
    node.sdo.download(index, 0, int(value).to_bytes(size, "little"))


def lengths(fb, plant):
    """Paid-out lengths of the drums' angles, through the rope's layers (cdpr.drum, tested on its own)."""
    from cabletrack.cdpr.drum import drum_from_plant

    return drum_from_plant(plant).length_from_angle(fb.drum_angles_rad)


@pytest.mark.timeout(90)
def test_nmt_start_pdo_mapping_and_the_cia402_walk(master, plant):
    assert isinstance(master, Drives)
    assert all(sw & 0x6F == 0x27 for sw in master.statuswords().values())  # enabled by the start-up
    for d in master.drives:
        d.node.sdo[0x6040].raw = 0x00  # disable voltage: SWITCH ON DISABLED, whatever ran before
        assert d.node.sdo[0x6041].raw & 0x4F == 0x40
    assert master.fault_reset()  # the walk back (no fault to reset)
    for d in master.drives:
        assert d.node.nmt.state == "OPERATIONAL"  # from its heartbeat
        # CiA 402-2 table 30: ready to switch on xxxx xxxx x01x 0001, switched on x01x 0011,
        # operation enabled x01x 0111 (after shutdown 0x06, switch on 0x07, enable operation 0x0F)
        walk = master.walk(d.cable)
        assert [cw for cw, _ in walk] == [0x06, 0x07, 0x0F]
        assert [sw & 0x6F for _, sw in walk] == [0x21, 0x23, 0x27]
        sdo = d.node.sdo
        # the mapping the master wrote at start-up, read back (index << 16 | sub << 8 | bits)
        assert [sdo[0x1600][s].raw for s in range(3)] == [2, 0x60400010, 0x607A0020]
        assert [sdo[0x1A00][s].raw for s in range(3)] == [2, 0x60410010, 0x60640020]
        assert [sdo[0x1A01][s].raw for s in range(3)] == [2, 0x21000020, 0x606C0020]
        assert sdo[0x1800][2].raw == 1 and sdo[0x1801][2].raw == 1  # on every SYNC
        assert sdo[0x1802][1].raw >> 31 == 1  # TPDO3 not valid
        assert sdo[0x1017].raw == 100 and sdo[0x1000].raw & 0xFFFF == 402
    with pytest.raises(Exception, match="0x06010002"):  # position actual is read-only
        master.drives[0].node.sdo[0x6064].raw = 5
    master.quick_stop()
    assert {state_from_statusword(s) for s in master.statuswords().values()} == {DriveState.QUICK_STOP_ACTIVE}
    assert all(sw & 0x6F == 0x07 for sw in master.statuswords().values())
    assert master.fault_reset()  # back to OPERATION ENABLED (through SWITCH ON DISABLED)
    assert all(sw & 0x6F == 0x27 for sw in master.statuswords().values())


@pytest.mark.timeout(90)
def test_a_move_reaches_its_target_in_counts_that_round_trip_to_metres(master, plant, clock):
    fb0 = master.feedback()
    assert fb0.fault == "" and np.all(fb0.tensions_n > 0)
    L0 = lengths(fb0, plant)
    clock.advance_by(5.0)
    step = np.linspace(-0.4, 0.4, len(L0))  # within 0.1 m/s over 5 s
    L = L0 + step
    master.command(clock.now(), L)
    clock.advance_by(30.0)  # the twin's winches are servos (lag, speed and acceleration limits): time to get there
    master.command(clock.now(), L)
    fb = master.feedback()
    from cabletrack.cdpr.drum import drum_from_plant

    # counts: the drum's angle for the length (layers and all) times 2^20 encoder counts per revolution
    want = np.round(drum_from_plant(plant).angle_from_length(L) * 2**20 / (2 * math.pi)).astype(int)
    cpm = 2**20 / (2 * math.pi * 0.15)  # counts per metre on the first layer (the tolerance below)
    for k, d in enumerate(master.drives):
        assert d.node.sdo[0x607A].raw == want[k]
        assert d.node.sdo[0x6064].raw == want[k]  # the drive's own position, by SDO
        assert master.statuswords()[d.cable] & 0x0400  # target reached (bit 10)
    np.testing.assert_array_equal(list(master.positions_counts().values()), want)  # ... and by TPDO
    np.testing.assert_allclose(lengths(fb, plant), L, atol=0.5 / cpm)
    assert fb.time == clock.now() and fb.fault == ""
    assert master.refused == 0 and master.incomplete_rounds == 0


@pytest.mark.timeout(90)
def test_limits_are_checked_before_sending_and_refused_as_events(master, plant, clock):
    L0 = lengths(master.feedback(), plant)
    cpm = master.counts_per_m
    d0 = master.drives[0]
    assert d0.node.sdo[0x607D][1].raw == math.floor(master.counts_of_length(5.0))
    assert d0.node.sdo[0x607D][2].raw == math.ceil(master.counts_of_length(35.0))
    target0 = d0.node.sdo[0x607A].raw
    master.take_events()
    rpdos = master.traffic()["tx"].get("rpdo1", 0)
    clock.advance_by(5.0)
    long = L0.copy()
    long[2] = 35.01
    master.command(clock.now(), long)
    fast = L0.copy()
    fast[5] += 0.1 * 5.0 * 1.3  # 30 % over the winch speed (25 % are tolerated)
    master.command(clock.now(), fast)
    master.command(clock.now(), L0[:3])
    ev = master.take_events()
    assert [e.kind for e in ev] == ["refused"] * 3 and master.refused == 3
    assert plant.cables[2].name in ev[0].message and "outside the cable range [5, 35] m" in ev[0].message
    assert plant.cables[5].name in ev[1].message and "0.13 m/s (+0.6500 m in 5 s)" in ev[1].message
    assert "expected 8 finite lengths" in ev[2].message
    assert master.traffic()["tx"].get("rpdo1", 0) == rpdos  # nothing was sent
    assert d0.node.sdo[0x607A].raw == target0
    np.testing.assert_allclose(lengths(master.feedback(), plant), L0, atol=1e-6)  # the drives held


@pytest.mark.timeout(90)
def test_pdo_traffic_per_set_point_is_counted_on_both_sides(master, plant, clock):
    L0 = lengths(master.feedback(), plant)
    n = len(master.drives)
    twin_rpdos = [twin_object(d.node, RPDO_COUNT) for d in master.drives]
    before = master.traffic()
    clock.advance_by(5.0)
    master.command(clock.now(), L0 + 0.05)
    after = master.traffic()
    diff = {side: {k: after[side].get(k, 0) - before[side].get(k, 0) for k in after[side]} for side in ("tx", "rx")}
    # profile position: TIME, per drive an RPDO with the new set-point and one clearing its bit, SYNC;
    # back: per drive TPDO1 (statusword, position) and TPDO2 (tension, velocity)
    assert diff["tx"]["time"] == 1 and diff["tx"]["sync"] == 1 and diff["tx"]["rpdo1"] == 2 * n
    assert diff["rx"]["tpdo1"] == n and diff["rx"]["tpdo2"] == n
    # the twin's own count of the RPDOs it received (an independent counter, in the other process)
    assert [twin_object(d.node, RPDO_COUNT) - r for d, r in zip(master.drives, twin_rpdos)] == [2] * n
    # a feedback at a new time is one round without set-points: TIME, SYNC, 2 TPDOs per drive
    clock.advance_by(5.0)
    b = master.traffic()
    master.feedback()
    a = master.traffic()
    assert a["tx"]["sync"] - b["tx"]["sync"] == 1 and a["tx"].get("rpdo1", 0) == b["tx"].get("rpdo1", 0)
    assert a["rx"]["tpdo1"] - b["rx"]["tpdo1"] == n


@pytest.mark.timeout(60)
def test_a_bus_or_drive_that_is_not_there_is_an_error_naming_it(plant, clock, tmp_path):
    from cabletrack.runtime.canopen import CanopenError

    with pytest.raises(ValueError, match=r"CANopen bus 'serial' channel '/nonexistent/tty': cannot open it"):
        CiA402Drives(CanopenConfig(interface="serial", channel="/nonexistent/tty"), plant, clock)
    with pytest.raises(ValueError, match=r"CANopen bus 'nosuchbus'.*cannot open it"):
        CiA402Drives(CanopenConfig(interface="nosuchbus", channel="x"), plant, clock)
    socat = subprocess.Popen(["socat", f"PTY,link={tmp_path}/a,raw,echo=0", f"PTY,link={tmp_path}/b,raw,echo=0"])
    try:
        while not ((tmp_path / "a").exists() and (tmp_path / "b").exists()):
            time.sleep(0.02)
        with pytest.raises(CanopenError, match=r"cable ne-upper \(node 1\): no heartbeat within 0.3 s on serial"):
            CiA402Drives(CanopenConfig(interface="serial", channel=str(tmp_path / "a"), start_timeout_ms=300), plant, clock)
    finally:
        _stop(socat)


@pytest.mark.timeout(90)
def test_cyclic_synchronous_position(bus, plant, clock):
    m = CiA402Drives(config(bus, mode="csp"), plant, clock)
    try:
        assert all(d.node.sdo[0x6061].raw == 8 for d in m.drives)  # modes of operation display: CSP
        L0 = lengths(m.feedback(), plant)
        clock.advance_by(5.0)
        b = m.traffic()["tx"].get("rpdo1", 0)
        m.command(clock.now(), L0 - 0.2)
        assert m.traffic()["tx"]["rpdo1"] - b == len(m.drives)  # one RPDO per drive and SYNC
        clock.advance_by(30.0)  # the servos get there
        m.command(clock.now(), L0 - 0.2)
        np.testing.assert_allclose(lengths(m.feedback(), plant), L0 - 0.2, atol=1e-6)
        assert all(sw & 0x1400 == 0x1400 for sw in m.statuswords().values())  # following, reached
    finally:
        m.close()
    back = CiA402Drives(config(bus), plant, clock)  # profile position again, for the tests after
    back.close()


class Tee:
    """The CANopen drives, their set-points also moving a local copy of the twin's plant, so that the
    cycle's frames (made here) see the receiver where the drives put it; the feedback is CANopen's."""

    def __init__(self, drives, local):
        self.drives, self.local, self.cables = drives, local, drives.cables

    def command(self, t, lengths_m):
        n = self.drives.rounds
        self.drives.command(t, lengths_m)
        if self.drives.rounds > n:  # sent, not refused
            self.local.command(t, lengths_m)

    def feedback(self):
        return self.drives.feedback()

    def close(self):
        self.drives.close()


@pytest.mark.timeout(60)
def test_a_drive_faults_when_the_masters_heartbeat_stops(bus, plant, clock):
    m = CiA402Drives(config(bus, master_node_id=100, heartbeat_timeout_ms=500), plant, clock)
    d0 = m.drives[0]
    assert d0.node.sdo[0x1016][1].raw == 100 << 16 | 500  # the master's id, the consumer time [ms]
    m.close()  # its heartbeat stops: each drive faults after 500 ms
    time.sleep(0.8)
    m = CiA402Drives(config(bus), plant, clock)  # a master without a heartbeat: consumers off
    try:
        assert all(state_from_statusword(sw) is DriveState.FAULT for sw in m.statuswords().values())
        assert all(d.node.sdo[0x1003][1].raw == 0x8130 for d in m.drives)  # heartbeat error, in the error field
        assert m.drives[0].node.sdo[0x1016][1].raw == 0
        assert m.fault_reset()
        assert all(sw & 0x6F == 0x27 for sw in m.statuswords().values())
    finally:
        m.close()


@pytest.mark.timeout(120)
def test_cycle_estop_on_a_lost_heartbeat_and_on_emcy_then_the_operator_reset(bus, plant, clock, tmp_path):
    from cabletrack.runtime.config import resolve, run_config_from_dict
    from cabletrack.runtime.cycle import Backends, Cycle
    from cabletrack.runtime.operator import OperatorChannel
    from cabletrack.runtime.states import Command
    from cabletrack.runtime.telemetry import TelemetryWriter, read_events
    from cabletrack.runtime.twin import TwinDrives, TwinFrames, TwinWeather, TwinWorld

    start = START + dt.timedelta(hours=1)  # after every time the twin's drives have seen
    cfg, plant = resolve(run_config_from_dict({
        "plant": "mosaic-30m", "speed": "max", "start_utc": start.isoformat(),
        "end_utc": (start + dt.timedelta(hours=1)).isoformat(), "backend": {"drives": "canopen"},
        "rates": {"frame_rate_hz": 1.0}, "canopen": {"interface": "serial", "channel": bus["channel"], "twin": True,
                                                     "heartbeat_timeout_ms": 600}}))
    run_clock = SourceClock(start - dt.timedelta(minutes=5))
    drives = CiA402Drives(cfg.canopen, plant, run_clock)
    world = TwinWorld(plant, start, cfg.end_utc, cfg.rates.control_period_s)
    frames = TwinFrames(world, cfg.cameras, 1.0)
    channel = DriveResetChannel(OperatorChannel(), drives)
    db = tmp_path / "run.sqlite"
    writer = TelemetryWriter(db, cables=drives.cables)
    cycle = Cycle(cfg, plant, Backends(frames, Tee(drives, TwinDrives(world, run_clock)), TwinWeather(world), run_clock),
                  writer, operator=channel)
    node3 = drives.drives[2].node
    try:
        cycle.commission()
        states = []

        def run(n, command=None):
            for _ in range(n):
                req = channel.take()
                cycle.step(command) if req is None else cycle.step(request=req)
                command = None
                states.append(cycle.machine.state.value)

        run(2, Command.TRACK)
        assert states[-1] != "ESTOP" and not drives.refused, [e.message for e in drives.events if e.kind == "refused"]
        # a lost heartbeat: the node still answers SDOs and PDOs, only its heartbeat stops
        twin_object(node3, HEARTBEAT_SILENCE, 1, 1)
        time.sleep(0.8)  # > the 600 ms consumer time (wall)
        run(3)
        assert states[-1] == "ESTOP"
        twin_object(node3, HEARTBEAT_SILENCE, 0, 1)
        time.sleep(0.3)
        channel.submit("reset", user="op", source="test")
        run(1)
        assert states[-1] == "IDLE" and channel.last_reset_ok
        run(1, Command.TRACK)
        assert states[-1] != "ESTOP"
        # a drive fault: EMCY 0x2310 (continuous over-current) from node 6
        twin_object(drives.drives[5].node, FAULT_INJECT, 0x2310, 2)
        time.sleep(0.2)
        run(1)
        assert states[-1] == "ESTOP"
        assert drives.drives[5].node.sdo[0x1001].raw == 0x03  # error register: generic + current
        assert drives.drives[5].node.sdo[0x1003][1].raw == 0x2310  # the newest of the error field
        channel.submit("reset", user="op", source="test")
        run(1)
        assert states[-1] == "IDLE" and drives.drives[5].node.sdo[0x1001].raw == 0
        assert all(sw & 0x6F == 0x27 for sw in drives.statuswords().values())
        # the operator's estop quick-stops the drives; the reset enables them again
        channel.submit("estop", user="op", source="test")
        run(1)
        assert states[-1] == "ESTOP" and all(sw & 0x6F == 0x07 for sw in drives.statuswords().values())
        channel.submit("reset", user="op", source="test")
        run(1)
        assert states[-1] == "IDLE" and all(sw & 0x6F == 0x27 for sw in drives.statuswords().values())
    finally:
        twin_object(node3, HEARTBEAT_SILENCE, 0, 1)
        writer.close()
        drives.close()
    ev = read_events(db)
    tr = ev[ev["kind"] == "transition"]
    assert states[:2] == ["TRACKING", "TRACKING"]
    into = tr[tr["to_state"] == "ESTOP"]
    assert len(into) == 3 and list(tr[tr["from_state"] == "ESTOP"]["to_state"]) == ["IDLE"] * 3
    reasons = list(into["reason"])
    assert "no feedback" in reasons[0]  # the lost heartbeat: its feedback stopped
    assert "EMCY 0x2310" in reasons[1] and plant.cables[5].name in reasons[1]
    assert {e.kind for e in drives.events} >= {"heartbeat-lost", "heartbeat-back", "emcy", "fault-reset", "quick-stop"}

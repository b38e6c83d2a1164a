"""The CANopen drives over python-can's ``udp_multicast`` bus, inside a network namespace
(``unshare -n``: loopback up, multicast on, the multicast route on lo), and a test that fails if a
packet leaves: the namespace also has a veth pair with the default route on it, and its transmit
counter must stay at 0 while the twin's drives and the master talk (a datagram sent to the veth's
peer afterwards shows that the counter does count)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"

NETNS = """set -e
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
sysctl -qw net.ipv6.conf.all.disable_ipv6=1
sysctl -qw net.ipv6.conf.default.disable_ipv6=1
ip link add veth0 type veth peer name veth1
ip addr add 10.77.0.1/24 dev veth0
ip link set veth0 up
ip link set veth1 up
ip route add default via 10.77.0.2
exec "$@"
"""

# the body, run in the namespace: the twin's drives in a child process (stopped by its PID), the master here
BODY = r'''
import datetime as dt, json, os, select, socket, subprocess, sys, time
import numpy as np
from cabletrack.plant import load_plant
from cabletrack.runtime.backends import SourceClock
from cabletrack.runtime.canopen import CanopenConfig, CiA402Drives

def tx(dev):
    for line in open("/proc/net/dev"):
        if line.strip().startswith(dev + ":"):
            return int(line.split(":")[1].split()[9])  # transmitted packets
    raise SystemExit(f"no {dev}")

GROUP, START = "239.74.163.2", "2026-06-21T12:00:00+00:00"
out = {"veth_tx_before": tx("veth0")}
twin = subprocess.Popen([sys.executable, "-m", "cabletrack.runtime.canopen.twin", "--plant", "mosaic-30m",
                         "--interface", "udp_multicast", "--channel", GROUP, "--start", START], stdout=subprocess.PIPE, text=True)
try:
    assert select.select([twin.stdout], [], [], 60)[0], "the twin's drives did not come up"
    out["twin"] = json.loads(twin.stdout.readline())
    plant = load_plant("mosaic-30m")
    clock = SourceClock(dt.datetime.fromisoformat(START))
    m = CiA402Drives(CanopenConfig(interface="udp_multicast", channel=GROUP, twin=True, heartbeat_timeout_ms=1000), plant, clock)
    try:
        L0 = m.encoder.drum.length_from_angle(m.feedback().drum_angles_rad)
        for k in range(1, 6):
            clock.advance_by(5.0)
            m.command(clock.now(), L0 + 0.1 * k)
        clock.advance_by(30.0)  # the twin's winches are servos: time to reach the last set-point
        m.command(clock.now(), L0 + 0.5)
        fb = m.feedback()
        out["moved_m"] = (m.encoder.drum.length_from_angle(fb.drum_angles_rad) - L0).tolist()
        out["statuswords"] = list(m.statuswords().values())
        out["traffic"] = m.traffic()
    finally:
        m.close()
    out["veth_tx_after"] = tx("veth0")
    out["lo_tx"] = tx("lo")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.sendto(b"probe", ("10.77.0.2", 9))  # a packet that does leave: the counter counts it
    time.sleep(0.2)
    out["veth_tx_probe"] = tx("veth0")
finally:
    twin.terminate()
    twin.wait(timeout=10)
print(json.dumps(out))
'''


@pytest.mark.timeout(120)
def test_udp_multicast_bus_in_a_namespace_sends_nothing_off_loopback(tmp_path):
    (tmp_path / "netns.sh").write_text(NETNS)
    (tmp_path / "body.py").write_text(BODY)
    p = subprocess.Popen(["unshare", "-n", "sh", str(tmp_path / "netns.sh"), sys.executable, str(tmp_path / "body.py")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={"PYTHONPATH": str(SRC), "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"})
    try:
        stdout, stderr = p.communicate(timeout=110)
    finally:
        if p.poll() is None:
            p.kill()  # by its PID (the namespace's processes end with it)
            p.wait()
    assert p.returncode == 0, stderr[-3000:]
    out = json.loads(stdout.strip().splitlines()[-1])
    n = len(out["twin"]["node_ids"])
    t = out["traffic"]
    # the bus ran: 5 set-points, each TIME + 2 RPDOs per drive + SYNC, 2 TPDOs per drive back
    assert t["tx"]["rpdo1"] == 6 * 2 * n and t["rx"]["tpdo1"] >= 7 * n and t["rx"]["heartbeat"] > 0
    assert out["moved_m"] == pytest.approx([0.5] * n, abs=1e-6)
    assert all(sw & 0x046F == 0x0427 for sw in out["statuswords"])  # operation enabled, target reached
    assert out["lo_tx"] > t["tx"]["rpdo1"]  # it went over loopback
    assert out["veth_tx_after"] - out["veth_tx_before"] == 0, "a packet left the namespace's loopback"
    assert out["veth_tx_probe"] - out["veth_tx_after"] >= 1  # ... and the counter would have seen it

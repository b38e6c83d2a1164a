"""Hardware in the loop over GigE Vision and CANopen: `cabletrack twin serve` (the true plant in its
own process: each camera an Aravis GvFakeCamera on its own loopback address, frames rendered from the
true pose; each winch a CiA 402 drive node on a udp_multicast CAN bus) and `cabletrack run --config
hil.toml` (GigE Vision frames -> LED detection in workers -> pose -> controller -> CiA 402 drives ->
telemetry), both in one network namespace (``unshare -n``), started and stopped by PID
(tests/runtime/hil_scenario.py), 90 s of noon in real time. The loop is closed: the
receiver tracks within 40 mm of the target by the twin's truth, the measurement agrees with the
truth, and the telemetry's traffic event counts every camera's frames and GVSP packets and the CAN
frames."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
SRC = HERE.parents[1] / "src"


@pytest.mark.timeout(300)
def test_hil_closes_the_loop_over_gige_and_canopen(tmp_path):
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.fail("unshare and ip (util-linux, iproute2) are needed for the network namespace")
    setup = ("ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && "
             + " && ".join(f"ip addr add 127.0.0.{i}/32 dev lo" for i in (2, 3, 4, 5)))
    cmd = ["unshare", "-n", "sh", "-c", f'{setup} && cd "$3" && exec "$0" "$1" "$2" "$3"', sys.executable,
           str(HERE / "hil_scenario.py"), str(HERE / "hil_test.toml"), str(tmp_path)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=280,
                       env={"PYTHONPATH": str(SRC), "PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "HIL_TIMEOUT_S": "220"})
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    # 90 s of plant time at 5 s cycles is 18; the run's start-up (imports, compiled kernels, four
    # GigE connections) takes some of them while the twin's clock already runs
    assert res["run"]["cycles"] >= 10, res["run"]
    true = res["summary"]["true"]  # the twin's truth against the target, TRACKING and not slewing
    assert true["tracking_cycles"] >= 5 and true["position_error_p95_m"] < 0.040
    assert res["measured_vs_truth"]["p50_m"] < 0.015
    cams = res["traffic"]["cameras"]
    assert set(cams) == {"e-low", "n-low", "w-low", "s-low"}
    for name, c in cams.items():
        served = res["twin"]["cameras"][name]["frames"]
        assert 5 <= c["frames"] <= served and c["n_received_packets"] > 100 * c["frames"] and c["connected"]
    assert res["traffic"]["detection"]["detected"] >= 20 and res["traffic"]["detection"]["failed"] == 0, res["traffic"]["detection"]
    can = res["traffic"]["can"]  # one bus round per command (and per feedback read at a new time)
    # (a set-point set beyond the drives' speed check is refused and counted: a late cycle on a busy
    # machine can ask for one; the loop goes on)
    assert can["rounds"] >= res["run"]["cycles"] and can["refused"] <= 2 and can["incomplete_rounds"] <= 2
    assert can["tx"]["rpdo1"] >= 8 * res["run"]["cycles"] and 0.9 * res["twin"]["can"]["tx"]["tpdo1"] <= can["rx"]["tpdo1"] <= res["twin"]["can"]["tx"]["tpdo1"]
    assert res["latency_p50_p99_s"]["detection"] is not None

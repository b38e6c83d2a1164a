"""Hardware in the loop over GigE Vision and CANopen: `cabletrack twin serve` (the true plant in its
own process: each camera an Aravis GvFakeCamera on its own loopback address, frames rendered from the
true pose; each winch a CiA 402 drive node on a udp_multicast CAN bus) and `cabletrack run --config
hil.toml` (GigE Vision frames -> LED detection in workers -> pose -> controller -> CiA 402 drives ->
telemetry), both in one network namespace (``unshare -n``), started and stopped by PID
(tests/runtime/hil_scenario.py), 90 s of noon in real time. The loop is closed: the
receiver tracks within 40 mm of the target by the twin's truth, the measurement agrees with the
truth, and the telemetry's traffic event counts every camera's frames and GVSP packets and the CAN
frames. In the middle of it one camera is power-cycled (``twin serve --outage n-low:50:20``: its
address silent for 20 s): its camera watchdog holds the receiver (HOLD, the event naming the
camera), the GigE Vision source loses it and connects again when it is back, and the run tracks
again (docs/hil.md)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
SRC = HERE.parents[1] / "src"
# n-low off 50 s into the twin's time (the run's clock starts 10 to 19 s after the twin's), for 20 s:
# longer than the camera watchdog's 3 frame periods (15 s), so that the HOLD is the camera's
OUT, OUT_AT_S, OUT_FOR_S = "n-low", 50.0, 20.0


@pytest.mark.timeout(300)
def test_hil_closes_the_loop_over_gige_and_canopen(tmp_path):
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.fail("unshare and ip (util-linux, iproute2) are needed for the network namespace")
    setup = ("ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && "
             + " && ".join(f"ip addr add 127.0.0.{i}/32 dev lo" for i in (2, 3, 4, 5)))
    cmd = ["unshare", "-n", "sh", "-c", f'{setup} && cd "$3" && exec "$0" "$1" "$2" "$3"', sys.executable,
           str(HERE / "hil_scenario.py"), str(HERE / "hil_test.toml"), str(tmp_path)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=280,
                       env={"PYTHONPATH": str(SRC), "PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "HIL_TIMEOUT_S": "220",
                            "HIL_OUTAGE": f"{OUT}:{OUT_AT_S:g}:{OUT_FOR_S:g}"})
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    # 90 s of plant time at 5 s cycles is 18; the run's start-up (imports, compiled kernels, four
    # GigE connections) takes some of them while the twin's clock already runs
    assert res["run"]["cycles"] >= 10, res["run"]
    true = res["summary"]["true"]  # the twin's truth against the target, TRACKING and not slewing
    # the first three cycles after the slew from the stow settle on the first measurements: 20 to
    # 70 mm from run to run (the figure that made this test flaky); tracking after them: < 40 mm
    settled = res["true_settled"]
    assert true["tracking_cycles"] >= 5 and true["position_error_max_m"] < 0.100, (true, settled)
    assert settled["cycles"] >= 4 and settled["p95_m"] < 0.040, settled
    assert res["measured_vs_truth"]["p50_m"] < 0.015
    cams = res["traffic"]["cameras"]
    assert set(cams) == {"e-low", "n-low", "w-low", "s-low"}
    for name, c in cams.items():
        served = res["twin"]["cameras"][name]["frames"]  # over both of its lives for the one that was out
        assert 5 <= c["frames"] <= served and c["n_received_packets"] > 100 * c["frames"] and c["connected"]
        if name != OUT:  # the others: one connection all along
            assert c["connects"] == 1 and "lost" not in c and "disconnects" not in c, (name, c)
    # the camera that was out missed the triggers of its 20 s (3 at least, of 5 s each)
    assert cams[OUT]["frames"] <= min(c["frames"] for n, c in cams.items() if n != OUT) - 3
    # (one frame of one run in eleven failed in the detector, its reason not recorded then: now the
    # traffic event keeps the reasons; one such frame is delivered blob-less and the loop goes on)
    det = res["traffic"]["detection"]
    assert det["detected"] >= 20 and det["failed"] <= 1 and len(det["errors"]) == det["failed"], det
    can = res["traffic"]["can"]  # one bus round per command (and per feedback read at a new time)
    # (a set-point set beyond the drives' speed check is refused and counted: a late cycle on a busy
    # machine can ask for one; the loop goes on)
    assert can["rounds"] >= res["run"]["cycles"] and can["refused"] <= 2 and can["incomplete_rounds"] <= 2
    assert can["tx"]["rpdo1"] >= 8 * res["run"]["cycles"] and 0.9 * res["twin"]["can"]["tx"]["tpdo1"] <= can["rx"]["tpdo1"] <= res["twin"]["can"]["tx"]["tpdo1"]
    assert res["latency_p50_p99_s"]["detection"] is not None
    # the power-cycled camera, by the twin's log (wall-clock times) and the run's telemetry and stats
    o = res["outage"]
    tw = o["twin"]
    assert tw["camera"] == OUT and "error" not in tw
    assert abs(tw["twin_down_s"] - OUT_AT_S) < 1.0 and abs(tw["twin_up_s"] - OUT_AT_S - OUT_FOR_S) < 1.0
    assert tw["last_frame"] <= tw["down"] < tw["up"] < tw["first_frame"]
    g = o["gige"]  # the GigE Vision source lost it once (silent for lost_after_s) and connected again
    assert g["connects"] == 2 and g["disconnects"] == 1 and g["lost"] == 1 and g["connected"], g
    # its camera watchdog (no frame for 3 periods of 5 s) held the receiver: a HOLD naming the camera
    assert o["hold_events"] and o["hold_reason"].startswith(f"camera {OUT}: no frame for "), o
    # seen in the telemetry 15 s after the last frame and within two cycles more (the last frame
    # came up to a period before the camera went off)
    assert 10.0 < o["time_to_hold_s"] < 30.0, o
    # back: the source reconnects (with backoff: up to 8 s between tries) and triggers it again, and
    # the run tracks again (no STOW between: the HOLD is shorter than hold_timeout_s)
    assert o["first_frame_after_return_s"] < 15.0, o
    assert o["tracking_again_reason"] == "measurement back" and o["states_between"] == [], o
    assert o["tracking_after_return_s"] < 25.0 and 0 < o["hold_run_s"] <= 30.0, o

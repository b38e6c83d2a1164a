"""Hardware in the loop over GigE Vision: `cabletrack twin serve` (the true plant in its own process,
each camera an Aravis GvFakeCamera on its own loopback address, frames rendered from the true pose)
and `cabletrack run --config hil.toml` (GigE Vision frames -> LED detection in workers -> pose ->
telemetry), both processes in one network namespace (``unshare -n``), started and stopped by PID
(tests/runtime/hil_scenario.py). The run measures the twin's receiver within 40 mm of the truth the
twin wrote, and the telemetry's traffic event counts every camera's frames and GVSP packets."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
SRC = HERE.parents[1] / "src"


@pytest.mark.timeout(240)
def test_hil_measures_the_twin_over_gige(tmp_path):
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.fail("unshare and ip (util-linux, iproute2) are needed for the network namespace")
    setup = "ip link set lo up && " + " && ".join(f"ip addr add 127.0.0.{i}/32 dev lo" for i in (2, 3, 4, 5))
    cmd = ["unshare", "-n", "sh", "-c", f'{setup} && cd "$3" && exec "$0" "$1" "$2" "$3"', sys.executable,
           str(HERE / "hil_scenario.py"), str(HERE / "hil_test.toml"), str(tmp_path)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=230,
                       env={"PYTHONPATH": str(SRC), "PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "HIL_TIMEOUT_S": "180"})
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["run"]["cycles"] >= 10
    m = res["measured_vs_truth"]
    # the cameras' first frames come while the twin renders them; then nearly every cycle measures
    assert m["n_valid"] >= m["n"] // 2 and m["p95_m"] < 0.040 and m["p50_m"] < 0.015
    cams = res["traffic"]["cameras"]
    assert set(cams) == {"e-low", "n-low", "w-low", "s-low"}
    for name, c in cams.items():
        served = res["twin"]["cameras"][name]["frames"]
        assert 5 <= c["frames"] <= served and c["n_received_packets"] > 100 * c["frames"] and c["connected"]
    assert res["traffic"]["detection"]["detected"] >= 20 and res["traffic"]["detection"]["failed"] == 0
    assert res["latency_p50_p99_s"]["detection"] is not None

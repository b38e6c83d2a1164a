"""The GigE Vision frame source against real GigE Vision cameras on loopback, each scenario in its own
network namespace (``unshare -n``; tests/runtime/gige_scenarios.py): Aravis' arv-fake-gv-camera-0.8
(the settings read back by arv-tool-0.8, frame ids counting up, timestamps on the run's clock, lost
GVSP packets counted and survived, the camera killed and restarted: frames resume) and our in-process
GvFakeCamera serving known images (every pixel as sent, Mono8 and Mono16, the readout window's
origin); a camera of `twin serve` switched off and on again (TwinServer's outage: the address
silent, the source reconnects); nothing sent beyond loopback (a veth with the default route counts no packet); the [gige]
configuration's errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cabletrack.runtime.config import RunConfigError, run_config_from_dict

HERE = Path(__file__).resolve().parent
SRC = HERE.parents[1] / "src"


def scenario(name: str, timeout: float = 60.0) -> dict:
    """Run one scenario in a new network namespace with 127.0.0.2-4 on lo; its JSON result."""
    if shutil.which("arv-fake-gv-camera-0.8") is None or shutil.which("unshare") is None:
        pytest.fail("aravis-tools (arv-fake-gv-camera-0.8) and unshare are needed: `make sysdeps` installs them")
    setup = "ip link set lo up && " + " && ".join(f"ip addr add 127.0.0.{i}/32 dev lo" for i in (2, 3, 4))
    cmd = ["unshare", "-n", "sh", "-c", f'{setup} && exec "$0" "$1" "$2"', sys.executable,
           str(HERE / "gige_scenarios.py"), name]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                       env={"PYTHONPATH": str(SRC), "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"})
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.timeout(90)
def test_fake_camera_settings_frames_and_a_restart():
    r = scenario("fake_camera")
    assert r["connected"]
    # the settings, read back from the camera by Aravis' own tool
    c = r["control"]
    assert (c["Width"], c["Height"], c["OffsetX"], c["OffsetY"]) == ("320", "240", "16", "8")
    assert (c["PixelFormat"], c["ExposureTimeAbs"], c["GainRaw"], c["AcquisitionFrameRate"], c["TriggerMode"]) == \
        ("Mono16", "2500", "4", "20", "Off")
    assert r["shape"] == [240, 320] and r["dtype"] == "uint16" and r["origin"] == [16, 8] and r["exposure_s"] == 0.0025
    # 20 Hz free-run for 1.5 s: ids count up by one, timestamps 50 ms apart, on the run's (UTC) clock
    assert 20 <= r["n"] <= 32 and r["ids"] == list(range(r["n"]))
    assert abs(np.median(r["dt_s"]) - 0.05) < 0.01
    assert 0 <= min(r["ages_s"]) and max(r["ages_s"]) < 2.0
    # killed: nothing arrives; restarted: the frames resume, ids going on counting up
    assert r["during_gap"] == 0
    assert len(r["after"]) >= 10 and r["after"] == list(range(r["after"][0], r["after"][0] + len(r["after"])))
    assert r["after"][0] > r["ids"][-1] and r["resume_s"] < 8
    s = r["stats"]
    assert s["connects"] == 2 and s["disconnects"] == 1 and s["lost"] == 1 and s["connected"]
    assert s["frames"] == r["after"][-1] + 1  # every frame delivered was counted


@pytest.mark.timeout(60)
def test_lost_packets_counted_and_survived():
    r = scenario("lossy")  # arv-fake-gv-camera-0.8 -r 0.5: about 10 % of the GVSP packets dropped
    s = r["stats"]
    assert s["n_missing_packets"] > 0 and s["n_received_packets"] > 1000
    assert s["connects"] == 1 and "lost" not in s  # survived: no reconnection
    # 25 Hz for 3 s: most frames complete (missing packets resent or the frame dropped and counted)
    dropped = s.get("missing-packets", 0) + s.get("timeout", 0) + s.get("size-mismatch", 0)
    assert r["complete"] and r["n"] >= 40 and r["ids"] == sorted(r["ids"])
    assert r["n"] + dropped >= r["ids"][-1] + 1 - 2  # every frame id is delivered or counted as a bad buffer


@pytest.mark.timeout(60)
def test_known_images_round_trip_exactly():
    r = scenario("known_images")
    assert r["n"]["a"] >= 10 and r["n"]["bb"] >= 10
    # every frame is one of the images sent, pixel for pixel, in the order sent
    for name, dtype in (("a", "uint8"), ("bb", "uint16")):
        hits = [k for n, k, d in r["exact"] if n == name]
        assert None not in hits and hits == sorted(hits) and len(set(hits)) == len(hits)
        assert {d for n, k, d in r["exact"] if n == name} == {dtype}
        assert r["ids"][name] == list(range(len(hits)))
    # the readout windows the client set are what the camera filled and what the frames say
    assert r["windows"] == {"a": [[2000, 100, 400, 300, 8]], "bb": [[64, 32, 200, 150, 16]]}
    assert r["origins"] == {"a": [[2000, 100]], "bb": [[64, 32]]}


@pytest.mark.timeout(90)
def test_a_twin_camera_switched_off_and_on_is_lost_and_reconnected():
    r = scenario("twin_outage", timeout=80)  # TwinServer's outage: e-low off 2 s after the start, for 3 s
    o = r["outage"]
    assert o["camera"] == "e-low" and abs(o["twin_down_s"] - 2.0) < 0.5 and abs(o["twin_up_s"] - 5.0) < 0.5
    assert o["last_frame"] <= o["down"] < o["up"] < o["first_frame"]
    # while off, the address is silent: Aravis' own tool cannot connect (and no frame arrives)
    assert r["probe"]["during"] and "Can't connect" in r["probe"]["out"], r["probe"]
    assert r["n_before"] >= 1 and r["n_during"] == 0 and r["n_after"] >= 5
    # the source lost it once and connected again when it came back; the ids go on counting up
    s = r["stats"]
    assert s["connects"] == 2 and s["disconnects"] == 1 and s["lost"] == 1 and s["connected"]
    assert r["ids"] == list(range(len(r["ids"]))) and r["resume_s"] < 8
    # every frame the twin filled (over both of the camera's lives) arrived, none black
    assert r["twin"]["outages"] == 1 and r["twin"]["up"] and r["twin"]["fill_errors"] == 0
    assert s["frames"] == len(r["ids"]) and r["twin"]["frames"] - 1 <= s["frames"] <= r["twin"]["frames"]


@pytest.mark.timeout(60)
def test_nothing_leaves_loopback():
    r = scenario("no_leak")  # a veth carries the namespace's default route, as a real interface would
    assert r["n"]["a"] >= 5 and r["n"]["b"] >= 5
    assert r["tx_packets"] == 0  # no discovery broadcast, no GVCP or GVSP beyond the cameras' addresses


@pytest.mark.parametrize("gige, needle", [
    ({"cameras": [{"name": "e-low", "address": "camera.local"}]}, "IPv4 address"),
    ({"cameras": [{"name": "e-low", "address": "127.0.0.2"}, {"name": "n-low", "address": "127.0.0.2"}]}, "address"),
    ({"cameras": [{"name": "e-low", "address": "127.0.0.2", "roi": [0, 0, 0, 10]}]}, "width, height >= 1"),
    ({"cameras": [{"name": "e-low", "address": "127.0.0.2", "pixel_format": "RGB8"}]}, "Mono8"),
    ({}, "needs [[gige.cameras]]"),
])
def test_bad_gige_config_is_named(gige, needle):
    with pytest.raises(RunConfigError) as e:
        run_config_from_dict({"plant": "mosaic-30m", "backend": {"frames": "gige", "drives": "none"}, "gige": gige})
    assert needle in str(e.value) and "gige" in str(e.value)


def test_gige_cameras_must_be_the_plants():
    from cabletrack.runtime.config import resolve

    cfg = run_config_from_dict({"plant": "mosaic-30m", "backend": {"frames": "gige", "drives": "none"},
                                "gige": {"cameras": [{"name": "nope", "address": "127.0.0.2"}]}})
    with pytest.raises(RunConfigError, match="unknown camera"):
        resolve(cfg)
    cfg = run_config_from_dict({"plant": "mosaic-30m", "backend": {"frames": "gige", "drives": "none"},
                                "gige": {"cameras": [{"name": "e-low", "address": "127.0.0.2"}]}})
    assert resolve(cfg)[0].cameras == ["e-low"]
    with pytest.raises(RunConfigError, match="live"):  # a plant's cameras run in real time
        run_config_from_dict({"plant": "mosaic-30m", "speed": 4, "backend": {"frames": "gige", "drives": "none"},
                              "gige": {"cameras": [{"name": "e-low", "address": "127.0.0.2"}]}})

"""Scenarios of tests/runtime/test_gige.py, each run in its own network namespace (``unshare -n``,
loopback only, the cameras' addresses on lo): ``python gige_scenarios.py NAME`` prints one JSON line
of measurements, which the test checks. Every peer process is started here and stopped by its PID."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np

from cabletrack.runtime.backends import RealTimeClock
from cabletrack.runtime.gige import Gige, GigeFrames


def _fake(address: str, *extra: str) -> subprocess.Popen:
    p = subprocess.Popen(["arv-fake-gv-camera-0.8", "-i", address, "-s", "FAKE01", *extra],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(0.2)
    return p


def _stop(p: subprocess.Popen | None) -> None:
    if p is not None and p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _collect(it, seconds: float) -> list:
    out, t0 = [], time.monotonic()
    while time.monotonic() - t0 < seconds:
        f = next(it)
        if f.camera:
            out.append(f)
    return out


def _control(address: str, *features: str) -> dict:
    """The features read back by Aravis' own tool (an independent client)."""
    r = subprocess.run(["arv-tool-0.8", "-a", address, "control", *features], capture_output=True, text=True, timeout=20)
    vals = {}
    for line in r.stdout.splitlines():
        k, _, v = line.partition("=")
        vals[k.strip()] = v.strip().split(" ")[0]
    return vals


def fake_camera() -> dict:
    """arv-fake-gv-camera-0.8: free-run frames, the settings on the camera, then killed and restarted."""
    addr = "127.0.0.2"
    p = _fake(addr)
    res = {}
    cfg = Gige(cameras=[{"name": "cam", "address": addr, "roi": [16, 8, 320, 240], "pixel_format": "Mono16",
                         "exposure_us": 2500.0, "gain": 4.0}], trigger="free-run", lost_after_s=0.8,
               reconnect_min_s=0.2, reconnect_max_s=0.4)
    clock = RealTimeClock()
    src = GigeFrames(cfg, clock, 20.0)
    try:
        res["connected"] = src.wait_connected(10)
        it = src.frames()
        fs = _collect(it, 1.5)
        now = clock.now()
        res["n"] = len(fs)
        res["ids"] = [f.frame_id for f in fs]
        res["ages_s"] = [(now - f.timestamp).total_seconds() for f in fs]
        res["dt_s"] = np.diff([f.timestamp.timestamp() for f in fs]).tolist()
        res["shape"], res["dtype"] = list(fs[0].image.shape), str(fs[0].image.dtype)
        res["origin"], res["exposure_s"] = list(fs[0].origin_px), fs[0].exposure_s
        res["control"] = _control(addr, "Width", "Height", "OffsetX", "OffsetY", "PixelFormat", "ExposureTimeAbs",
                                  "GainRaw", "AcquisitionFrameRate", "TriggerMode")
        _collect(it, 0.3)
        while not src._q.empty():  # what arrived meanwhile
            next(it)
        _stop(p)
        p = None
        gap = _collect(it, 1.5)
        res["during_gap"] = len(gap)
        p = _fake(addr)
        t0 = time.monotonic()
        after = []
        while time.monotonic() - t0 < 10 and len(after) < 10:
            after += _collect(it, 0.2)
        res["after"] = [f.frame_id for f in after]
        res["resume_s"] = time.monotonic() - t0
        res["stats"] = src.stats()["cam"]
    finally:
        src.close()
        _stop(p)
    return res


def lossy() -> dict:
    """arv-fake-gv-camera-0.8 -r 0.5: GVSP packets lost (resends asked for, some frames incomplete)."""
    addr = "127.0.0.2"
    p = _fake(addr, "-r", "0.5")
    cfg = Gige(cameras=[{"name": "cam", "address": addr, "roi": [0, 0, 512, 512]}], trigger="free-run")
    src = GigeFrames(cfg, RealTimeClock(), 25.0)
    try:
        src.wait_connected(10)
        fs = _collect(src.frames(), 3.0)
        st = src.stats()["cam"]
    finally:
        src.close()
        _stop(p)
    return {"n": len(fs), "ids": [f.frame_id for f in fs], "stats": st,
            "complete": all(f.image.shape == (512, 512) for f in fs)}


def known_images() -> dict:
    """Our GvFakeCamera (twin_serve.FakeCamera) serving known images, software-triggered, Mono8 and
    Mono16: every pixel arrives as sent."""
    from cabletrack.runtime.twin_serve import FakeCamera

    sent = {}

    def pattern(k, w, h, bits):
        rng = np.random.default_rng(k)
        return rng.integers(0, 2 ** bits, (h, w), dtype=np.uint16 if bits == 16 else np.uint8)

    def fill_for(name):
        def fill(x0, y0, w, h, bits):
            k = sent.setdefault(name, [])
            k.append((x0, y0, w, h, bits))
            return pattern(1000 * len(name) + len(k), w, h, bits)

        return fill

    cams = [FakeCamera("127.0.0.3", "K8", fill_for("a"), sensor=(2448, 2048)),
            FakeCamera("127.0.0.4", "K16", fill_for("bb"), sensor=(2448, 2048))]
    cfg = Gige(cameras=[{"name": "a", "address": "127.0.0.3", "roi": [2000, 100, 400, 300]},
                        {"name": "bb", "address": "127.0.0.4", "roi": [64, 32, 200, 150], "pixel_format": "Mono16"}],
               trigger="software")
    src = GigeFrames(cfg, RealTimeClock(), 10.0)
    try:
        src.wait_connected(10)
        fs = _collect(src.frames(), 2.0)
        st = src.stats()
    finally:
        src.close()
        for c in cams:
            c.close()
    res = {"n": {c: sum(f.camera == c for f in fs) for c in ("a", "bb")}, "exact": [], "ids": {}, "origins": {},
           "windows": {c: sorted(set(map(tuple, v))) for c, v in sent.items()}, "stats": st}
    for name in ("a", "bb"):
        mine = [f for f in fs if f.camera == name]
        res["ids"][name] = [f.frame_id for f in mine]
        res["origins"][name] = sorted({tuple(f.origin_px) for f in mine})
        for f in mine:  # which fill it was: the k-th sent image, k counting up
            h, w = f.image.shape
            bits = 16 if f.image.dtype == np.uint16 else 8
            hits = [k for k in range(1, len(sent[name]) + 1)
                    if np.array_equal(f.image, pattern(1000 * len(name) + k, w, h, bits))]
            res["exact"].append([name, hits[0] if hits else None, str(f.image.dtype)])
    return res


def no_leak() -> dict:
    """A veth with the default route on it (what a real interface would be): the GigE Vision source,
    the fake camera and our GvFakeCamera send nothing through it (its transmit counter)."""
    def tx_packets() -> int:  # /proc/net/dev is this namespace's (/sys/class/net is the host's mount)
        for line in open("/proc/net/dev"):
            name, _, rest = line.partition(":")
            if name.strip() == "v0":
                return int(rest.split()[9])
        raise RuntimeError("no v0 in /proc/net/dev")

    for cmd in ("ip link add v0 type veth peer name v1", "sysctl -qw net.ipv6.conf.all.disable_ipv6=1",
                "ip addr add 10.9.0.1/24 dev v0", "ip link set v0 up", "ip link set v1 up",
                "ip route add default via 10.9.0.2"):
        subprocess.run(cmd.split(), check=True, timeout=10)
    from cabletrack.runtime.twin_serve import FakeCamera

    tx0 = tx_packets()
    p = _fake("127.0.0.2")
    ours = FakeCamera("127.0.0.3", "LEAK", lambda x0, y0, w, h, bits: np.zeros((h, w), np.uint8))
    cfg = Gige(cameras=[{"name": "a", "address": "127.0.0.2", "roi": [0, 0, 64, 64]},
                        {"name": "b", "address": "127.0.0.3", "roi": [0, 0, 64, 64]}], trigger="software")
    src = GigeFrames(cfg, RealTimeClock(), 10.0)
    try:
        src.wait_connected(10)
        fs = _collect(src.frames(), 1.5)
    finally:
        src.close()
        ours.close()
        _stop(p)
    return {"n": {c: sum(f.camera == c for f in fs) for c in "ab"}, "tx_packets": tx_packets() - tx0}


def twin_outage() -> dict:
    """`twin serve`'s outage (TwinServer with an Outage): one camera of the twin, rendered from the
    true pose, switched off 2 s after the start for 3 s; the GigE Vision source (2 Hz, software
    trigger) loses it, reconnects when it is back, and the frames resume. While it is off, Aravis'
    own tool (an independent client) cannot reach the address."""
    import datetime as dt

    from cabletrack.plant import load_plant
    from cabletrack.runtime.twin_serve import Outage, TwinServer

    start = dt.datetime(2026, 6, 21, 12, tzinfo=dt.timezone.utc)
    server = TwinServer(load_plant("mosaic-30m"), start, cameras=["e-low"], hours=0.1,
                        outages=[Outage("e-low", 2.0, 3.0)])
    cfg = Gige(cameras=[{"name": "e-low", "address": server.addresses["e-low"], "roi": [864, 912, 576, 560]}],
               trigger="software", lost_after_s=1.5, twin_served=True)
    src = GigeFrames(cfg, RealTimeClock(), 2.0)
    got, probe = [], None  # (Unix time of arrival, frame id)
    try:
        it = src.frames()
        t_end = time.monotonic() + 13.0
        while time.monotonic() < t_end:
            f = next(it)
            if f.camera:  # (arrival, id, when taken: the frame's timestamp; a loaded machine delivers late)
                got.append((time.time(), f.frame_id, f.timestamp.timestamp()))
            log = server.outage_log
            if probe is None and log and log[0]["up"] is None and time.time() - log[0]["down"] > 0.3:
                r = subprocess.run(["arv-tool-0.8", "-a", server.addresses["e-low"], "control", "DeviceSerialNumber"],
                                   capture_output=True, text=True, timeout=20)
                probe = {"rc": r.returncode, "out": (r.stdout + r.stderr)[-300:],
                         "during": server.outage_log[0]["up"] is None}
        st = src.stats()["e-low"]
        twin = server.stats()
    finally:
        src.close()
        server.close()
    o = twin["outages"][0]
    return {"outage": o, "probe": probe, "stats": st, "twin": twin["cameras"]["e-low"],
            "ids": [i for _, i, _ in got], "n_before": sum(t < o["down"] for t, _, _ in got),
            "n_during": sum(o["down"] + 0.05 < taken < o["up"] for _, _, taken in got),  # taken while off
            "n_after": sum(t > o["up"] for t, _, _ in got),
            "resume_s": min((t for t, _, _ in got if t > o["up"]), default=float("nan")) - o["up"]}


if __name__ == "__main__":
    print(json.dumps({"fake_camera": fake_camera, "lossy": lossy, "known_images": known_images,
                      "no_leak": no_leak, "twin_outage": twin_outage}[sys.argv[1]]()))

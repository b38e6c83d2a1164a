"""GigE Vision cameras through Aravis (``backend.frames = "gige"``): a ``FrameSource``.

Each camera is opened **by its address** (``Aravis.Camera.new("192.168.10.21")``), never by device
discovery (``update_device_list`` broadcasts a GVCP discovery on every interface). It is configured
from its ``[[gige.cameras]]`` entry: readout window (``roi``: OffsetX, OffsetY, Width, Height),
pixel format (Mono8 | Mono16), exposure [us], gain, and the trigger:

- ``free-run``: the camera runs at ``AcquisitionFrameRate`` (the run's frame rate);
- ``software``: ``TriggerMode On, TriggerSource Software``; the source executes ``TriggerSoftware``
  on every camera on one schedule (the frame rate, from one origin), so the frames of a trigger are
  taken within a few ms of each other (group by timestamp);
- ``line1``: a hardware trigger on the camera's Line1 (the plant's trigger generator); the source
  only receives.

One thread per camera owns its Aravis objects (GObject calls stay on it): it pops the stream's
buffers, copies a good one's pixels into a numpy array (the buffer goes back to the stream at
once) and queues a :class:`~cabletrack.runtime.detection.WindowFrame` (the window and its origin).
A buffer that is not ``SUCCESS`` (missing packets, timeouts, size mismatch ...) is counted by its
status and dropped; the stream's own counters (received, missing, resent packets ...) are read
into :meth:`GigeFrames.stats`. A camera that sends nothing for ``lost_after_s`` (at least 3 frame periods; 5 times that for
its first frame after connecting; the camera was
switched off, its process killed, the cable pulled) is closed and opened again with exponential
backoff (``reconnect_min_s`` doubling to ``reconnect_max_s``), for as long as the source runs;
meanwhile its camera watchdog sees the gap (HOLD) and the other cameras go on.

Frame ids: the GVSP block id, unwrapped (GigE Vision 1.x ids are 16 bit and skip 0), counted up
per camera from its first frame; a reconnected camera goes on from its last id. Timestamps: the
device's timestamp [ns, at the tick frequency] mapped to the host clock by the smallest
host-minus-device difference seen (a frame never arrives before it was taken: the minimum is the
offset plus the least transfer delay, a one-way clock estimate; re-estimated after a reconnect),
then onto the run's clock: ``t = clock.now() - speed * (host_now - host_time_of_frame)``; on the
plant (speed 1, the RealTimeClock) that is the frame's UTC time.

When no frame arrives for ``tick_s`` the source yields a *tick*: a Frame of camera ``""`` (no
camera's) at the clock's time, so that the cycle is never stalled by silent cameras (the grouper
drops it as an unknown camera).

Nothing is sent beyond the cameras' addresses: GVCP to each camera's port 3956 and the GVSP
stream it sends back.
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import queue
import threading
import time as _time
from collections import Counter
from typing import Iterator, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .backends import TICK_CAMERA, Frame
from .detection import WindowFrame

__all__ = ["GigeCamera", "Gige", "GigeFrames", "TICK_CAMERA", "gige_frames"]

_FORMATS = {"Mono8": (0x01080001, np.uint8), "Mono16": (0x01100007, np.uint16)}


class GigeCamera(BaseModel):
    """One ``[[gige.cameras]]`` entry: name (the plant's camera), address (IPv4), roi [x, y, w, h]
    [px] (None: the camera's current window), pixel_format, exposure_us [us], gain [dB or the
    camera's unit] (None: leave as set)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str
    address: str = Field(description="The camera's IPv4 address (opened by address, never discovered).")
    roi: tuple[int, int, int, int] | None = Field(None, description="Readout window x, y, width, height. [px]")
    pixel_format: Literal["Mono8", "Mono16"] = "Mono8"
    exposure_us: float | None = Field(None, gt=0, description="Exposure time. [us]")
    gain: float | None = Field(None, ge=0, description="Analog gain (the camera's unit).")

    @field_validator("address")
    @classmethod
    def _ipv4(cls, v):
        try:
            ipaddress.IPv4Address(v)
        except ValueError:
            raise ValueError(f"expected an IPv4 address such as 192.168.10.21 (cameras are opened by address, "
                             f"never by discovery), got {v!r}") from None
        return v

    @field_validator("roi")
    @classmethod
    def _roi(cls, v):
        if v is not None and (min(v[:2]) < 0 or min(v[2:]) < 1):
            raise ValueError(f"expected x, y >= 0 and width, height >= 1 [px], got {list(v)}")
        return v


class Gige(BaseModel):
    """``[gige]`` of run.toml: the GigE Vision cameras and how they are run."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    cameras: list[GigeCamera] = Field(default_factory=list)
    trigger: Literal["free-run", "software", "line1"] = "software"
    buffers: int = Field(8, ge=2, le=256, description="Stream buffers per camera.")
    packet_size: int | None = Field(None, ge=576, le=9000, description="GVSP packet size [bytes] (None: the camera's).")
    lost_after_s: float = Field(2.0, gt=0, description="No frame for this long: close and reopen the camera. [s]")
    reconnect_min_s: float = Field(0.5, gt=0, description="First reconnection wait, doubled each time. [s]")
    reconnect_max_s: float = Field(8.0, gt=0, description="Longest reconnection wait. [s]")
    tick_s: float = Field(0.2, gt=0, description="No frame from any camera for this long: a tick. [s]")
    first_frame_s: float = Field(30.0, ge=0, description="Longest wait for every camera's first frame at start. [s]")
    twin_served: bool = Field(False, description="The cameras are `cabletrack twin serve`'s: time may be scaled.")
    twin_truth: str | None = Field(None, description="The true-pose file of that `twin serve --truth` (telemetry's truth).")

    @model_validator(mode="after")
    def _unique(self):
        for key in ("name", "address"):
            vals = [getattr(c, key) for c in self.cameras]
            dup = sorted({v for v in vals if vals.count(v) > 1})
            if dup:
                raise ValueError(f"gige.cameras: each camera needs its own {key}; {dup} appear twice")
        return self


def _aravis():
    try:
        import gi

        gi.require_version("Aravis", "0.8")
        from gi.repository import Aravis
    except (ImportError, ValueError) as err:
        raise ValueError(f"GigE Vision needs Aravis 0.8 through PyGObject (Debian: gir1.2-aravis-0.8; pip: "
                         f"PyGObject<3.52; `make sysdeps`): {err}") from None
    return Aravis


class _Camera(threading.Thread):
    """One camera's thread: connect, configure, receive, reconnect (module docstring)."""

    def __init__(self, src: "GigeFrames", cfg: GigeCamera):
        super().__init__(name=f"gige {cfg.name}", daemon=True)
        self.src, self.cfg = src, cfg
        self.counts: Counter = Counter()  # frames, by buffer status, connects, disconnects, errors
        self.stream_stats: dict[str, int] = {}
        self.last_error = ""
        self.connected = threading.Event()
        self._fid_raw: int | None = None
        self._fid = -1
        self._offset_ns: int | None = None

    # --- connection ---------------------------------------------------------------------
    def _open(self):
        A = _aravis()
        cam = A.Camera.new(self.cfg.address)  # by address: a GVCP read of that address only
        g, c = self.src.cfg, self.cfg
        cam.stop_acquisition()
        if c.roi is not None:
            cam.set_region(*c.roi)
        cam.set_pixel_format(_FORMATS[c.pixel_format][0])
        if c.exposure_us is not None:
            cam.set_exposure_time(float(c.exposure_us))
        if c.gain is not None:
            cam.set_gain(float(c.gain))
        if g.packet_size is not None:
            cam.gv_set_packet_size(int(g.packet_size))
        cam.set_acquisition_mode(A.AcquisitionMode.CONTINUOUS)
        if g.trigger == "free-run":
            cam.clear_triggers()
            cam.set_frame_rate(self.src.wire_rate_hz)
        else:
            cam.set_trigger("Software" if g.trigger == "software" else "Line1")
        stream = cam.create_stream(None, None)
        if stream is None:
            raise RuntimeError("no stream channel")
        payload = cam.get_payload()
        for _ in range(g.buffers):
            stream.push_buffer(A.Buffer.new_allocate(payload))
        cam.start_acquisition()
        self._offset_ns = None  # a new device clock, maybe: estimate its offset again
        self._fid_raw = None  # a restarted camera counts its ids from its own start
        return cam, stream

    def _close(self, cam, stream) -> None:
        self._read_stats(stream)
        try:
            cam.stop_acquisition()
        except Exception:
            pass  # a camera that is gone cannot be told to stop

    def _read_stats(self, stream) -> None:
        if stream is None:
            return
        try:
            now = {stream.get_info_name(i): int(stream.get_info_uint64(i)) for i in range(stream.get_n_infos())
                   if stream.get_info_name(i).startswith("n_")}
        except Exception:
            return
        base = getattr(self, "_stats_base", {})
        self.stream_stats = {k: base.get(k, 0) + v for k, v in now.items()}
        self._stats_now = now

    def run(self) -> None:
        wait = self.src.cfg.reconnect_min_s
        while not self.src._stop.is_set():
            cam = stream = None
            try:
                cam, stream = self._open()
            except Exception as err:
                self.counts["connect failures"] += 1
                self.last_error = f"{self.cfg.address}: {err}"
                self.src._stop.wait(wait)
                wait = min(2 * wait, self.src.cfg.reconnect_max_s)
                continue
            self.counts["connects"] += 1
            self.connected.set()
            try:
                self._receive(cam, stream)
                wait = self.src.cfg.reconnect_min_s  # it delivered: start the backoff over
            except Exception as err:
                self.counts["errors"] += 1
                self.last_error = f"{self.cfg.address}: {err}"
            finally:
                self.connected.clear()
                self._close(cam, stream)
                # the stream's counters start again with a new stream: keep the totals
                self._stats_base = dict(self.stream_stats)
                del cam, stream
            if not self.src._stop.is_set():
                self.counts["disconnects"] += 1
                self.src._stop.wait(wait)
                wait = min(2 * wait, self.src.cfg.reconnect_max_s)

    def _receive(self, cam, stream) -> None:
        src = self.src
        software = src.cfg.trigger == "software"
        last = _time.monotonic()
        lost_s = max(src.cfg.lost_after_s, 3 * src.wire_period_s)
        first = True  # a camera's first frame may take longer (a served twin renders it then)
        while not src._stop.is_set():
            if software:
                slot = src.next_slot()
                src._stop.wait(max(slot - _time.monotonic(), 0.0))
                if src._stop.is_set():
                    return
                try:
                    cam.software_trigger()
                except Exception as err:  # an unanswered GVCP write: the frame is missed, the camera kept
                    self.counts["trigger failures"] += 1
                    self.last_error = f"{self.cfg.address}: {err}"
                timeout_s = src.wire_period_s
            else:
                timeout_s = min(src.cfg.lost_after_s, max(src.wire_period_s, 0.05))
            buf = stream.timeout_pop_buffer(int(timeout_s * 1e6))
            while buf is not None:
                if self._take(buf):
                    last, first = _time.monotonic(), False
                stream.push_buffer(buf)
                buf = stream.try_pop_buffer()
            self._read_stats(stream)
            if _time.monotonic() - last > (5 * lost_s if first else lost_s):
                self.counts["lost"] += 1
                return  # silent for too long: reopen

    # --- frames ---------------------------------------------------------------------------
    def _take(self, buf) -> bool:
        """Queue a good buffer's frame (True); count a bad one by its status (False)."""
        A = _aravis()
        status = buf.get_status()
        if status != A.BufferStatus.SUCCESS:
            self.counts[status.value_nick] += 1  # missing-packets, timeout, size-mismatch, aborted ...
            return False
        host_ns = int(buf.get_system_timestamp()) or _time.time_ns()
        dev_ns = int(buf.get_timestamp())
        x, y, w, h = buf.get_image_region()
        dtype = np.uint8 if buf.get_image_pixel_format() == _FORMATS["Mono8"][0] else np.uint16
        data = buf.get_data()
        need = w * h * np.dtype(dtype).itemsize
        if len(data) < need:
            self.counts["short"] += 1
            return False
        img = np.frombuffer(data, dtype=dtype, count=w * h).reshape(h, w).copy()
        fid = self._unwrap(int(buf.get_frame_id()))
        d = host_ns - dev_ns if dev_ns else 0
        self._offset_ns = d if self._offset_ns is None else min(self._offset_ns, d)
        frame_host_ns = (dev_ns + self._offset_ns) if dev_ns else host_ns
        self.counts["frames"] += 1
        self.src._put(self.cfg.name, fid, frame_host_ns, img, (int(x), int(y)), self.cfg)
        return True

    def _unwrap(self, raw: int) -> int:
        prev = self._fid_raw
        self._fid_raw = raw
        if prev is None:
            step = 1
        elif raw > prev:
            step = raw - prev
        elif prev - raw > 32768:  # a 16-bit block id wrapped (65535 -> 1: GVSP skips 0)
            step = raw + 65535 - prev
        else:
            step = 1  # the camera restarted its count (a reconnect): go on counting up
        self._fid += max(step, 1)
        return self._fid


class GigeFrames:
    """The GigE Vision cameras (``FrameSource``; module docstring). cfg: the ``[gige]`` section;
    clock: the run's clock; frame_rate_hz: the run's frame rate [Hz] (of run time); speed: the
    run's speed [1] (1 on the plant: the wire's frame rate is frame_rate_hz * speed);
    sensors: name -> (H, W), the plant's full frame sizes (for the frames' ``full_shape``)."""

    def __init__(self, cfg: Gige, clock, frame_rate_hz: float, *, speed: float = 1.0, sensors=None):
        if not cfg.cameras:
            raise ValueError("backend.frames = 'gige' needs [[gige.cameras]] entries (name, address)")
        if not frame_rate_hz > 0 or not speed > 0:
            raise ValueError(f"frame_rate_hz and speed must be > 0, got {frame_rate_hz}, {speed}")
        _aravis()  # fail now, not in a thread, when the bindings are missing
        self.cfg, self.clock, self.speed = cfg, clock, float(speed)
        self.cameras = tuple(c.name for c in cfg.cameras)
        self.frame_rate_hz = float(frame_rate_hz)
        self.wire_rate_hz = self.frame_rate_hz * self.speed
        self.wire_period_s = 1.0 / self.wire_rate_hz
        self.sensors = dict(sensors or {})
        self._q: queue.Queue = queue.Queue(maxsize=1000)
        self._stop = threading.Event()
        self._slot_lock = threading.Lock()
        self._origin = _time.monotonic() + 0.05
        self.dropped = 0  # frames lost because the queue was full (the cycle fell behind)
        self.ticks = 0
        self._cams = [_Camera(self, c) for c in cfg.cameras]
        for c in self._cams:
            c.start()

    def next_slot(self) -> float:
        """The next software-trigger instant on the monotonic clock (one schedule for every camera)."""
        now = _time.monotonic()
        k = max(np.ceil((now - self._origin) / self.wire_period_s), 0)
        return self._origin + k * self.wire_period_s

    def wait_connected(self, timeout_s: float = 10.0) -> bool:
        """Wait until every camera is connected once (True) or the timeout passes (False)."""
        end = _time.monotonic() + timeout_s
        return all(c.connected.wait(max(end - _time.monotonic(), 0)) for c in self._cams)

    def wait_frames(self, timeout_s: float = 30.0) -> list[str]:
        """Wait until every camera has sent a frame, or the timeout passes; the cameras that have not
        (the run starts anyway: their watchdogs see them missing)."""
        end = _time.monotonic() + timeout_s
        while _time.monotonic() < end and any(c.counts["frames"] == 0 for c in self._cams):
            _time.sleep(0.05)
        return [c.cfg.name for c in self._cams if c.counts["frames"] == 0]

    def _put(self, name, fid, frame_host_ns, img, origin, cam: GigeCamera) -> None:
        age_s = max(_time.time_ns() - frame_host_ns, 0) * 1e-9
        t = self.clock.now() - _dt.timedelta(seconds=self.speed * age_s)
        exp = cam.exposure_us * 1e-6 if cam.exposure_us is not None else float("nan")
        f = WindowFrame(name, fid, t, exp, image=img, origin_px=origin, full_shape=self.sensors.get(name, (0, 0)))
        try:
            self._q.put_nowait(f)
        except queue.Full:
            self.dropped += 1

    def frames(self) -> Iterator[Frame]:
        while not self._stop.is_set():
            try:
                yield self._q.get(timeout=self.cfg.tick_s)
            except queue.Empty:
                self.ticks += 1
                yield Frame(TICK_CAMERA, -1, self.clock.now())

    def stats(self) -> dict[str, dict]:
        """Per camera: frames, buffers by status, connects, disconnects, lost, the stream's packet
        counters (n_received_packets, n_missing_packets, n_resent_packets ...), the last error."""
        return {c.cfg.name: {**dict(c.counts), **c.stream_stats, "connected": c.connected.is_set(),
                             "last_error": c.last_error} for c in self._cams}

    def close(self) -> None:
        self._stop.set()
        for c in self._cams:
            c.join(timeout=5.0)


def gige_frames(cfg, plant, clock):
    """The cameras of a resolved RunConfig with ``backend.frames = "gige"``: GigeFrames behind the LED
    detection's worker pool (``[detection]``), the plant's full frame sizes on the frames."""
    from .detection import DetectingSource

    sensors = {c.name: (c.image_height, c.image_width) for c in plant.cameras}
    speed = 1.0 if cfg.speed == "max" else float(cfg.speed)
    g = cfg.gige.model_copy(update={"cameras": [c for c in cfg.gige.cameras if c.name in cfg.cameras]})
    src = GigeFrames(g, clock, cfg.rates.frame_rate_hz, speed=speed, sensors=sensors)
    src.wait_frames(g.first_frame_s)  # the cameras answer before the first cycle (or their watchdogs say so)
    return DetectingSource.from_config(src, cfg.detection)

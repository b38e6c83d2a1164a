"""The true plant behind the protocols: ``cabletrack twin serve``.

A separate process holds the twin's world (``runtime.twin.TwinWorld``: the true plant, its wind and
temperature, the receiver's true pose) and serves

- each camera as a GigE Vision camera: :class:`FakeCamera`, an Aravis ``GvFakeCamera`` in this
  process on its own loopback address (127.0.0.2, .3, ... in a network namespace made with
  ``unshare -n`` where those addresses were added to ``lo``: the fake camera binds the interface
  that has its exact address). Its frames are filled by a Python function through
  ``arv_fake_camera_set_fill_pattern`` (registered with ctypes: the GIR marks the callback
  ``scope="call"``, so a PyGObject closure would be freed after the call): when the client's
  trigger comes, the camera's window (the client's OffsetX/OffsetY/Width/Height) is copied from
  the frame a renderer thread made ahead of it (the fake camera's thread also answers GVCP: a
  render there, 0.05 to 0.4 s, would time the client's commands out), rendered from
  the receiver's true pose (``TwinImages.render``, ``sim.render``), in the client's
  pixel format (Mono8: 8 bit; Mono16: 12-bit data, the usual machine-vision depth), and copied
  into the buffer. The renderer renders every camera of a round at one instant's true pose (a
  trigger), at most one round before the client's trigger (every move of the drives makes it
  start again); when the next frame is not ready yet, the
  last one is served again (counted: ``served_again``). Each frame's device timestamp is the moment
  its pose was taken (the exposure), not the moment it is sent: a frame served again is as old as it
  is, and timestamp grouping keeps it out of a newer trigger's set. The sensor's size registers are set to the plant camera's (2448 x 2048 for the
  mosaic), wider than the fake camera's default 2048;
- the winches, when a bus is given, as CiA 402 drive nodes on CANopen wrapping the twin's drives
  (``serve_twin_drives`` of the CANopen backend; see docs/hil.md);
- outages (:class:`Outage`): a camera power-cycled on the plant. At ``start_s`` of the twin's time its
  GvFakeCamera is stopped (its thread joined, its sockets closed: the address answers no GVCP and
  sends no GVSP, a client's connection attempt times out), and ``duration_s`` later a new one starts
  on the same address, with a camera's power-on state (the client configures it again: window, pixel
  format, trigger) and nothing of the old one's frames (no frame rendered before the outage is
  served after it). Each outage is logged with its wall-clock times (``stats()["outages"]``).

Time: the twin's own clock, ``ScaledClock(start, speed)``, from the moment it is ready. The frames'
device timestamps are the host's clock (the client maps them onto its run's clock).
"""

from __future__ import annotations

import ctypes
import datetime as _dt
import threading
import time as _time
from typing import Callable, NamedTuple, Sequence

import numpy as np

__all__ = ["FakeCamera", "Outage", "TwinServer", "camera_addresses", "parse_outage", "write_truth",
           "TruthReader"]

_MONO8, _MONO16 = 0x01080001, 0x01100007
_SENSOR_WIDTH_REG, _SENSOR_HEIGHT_REG = 0x11C, 0x118  # the fake camera's SensorWidth/Height registers
_FILL = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32, ctypes.c_uint32)
_lib = None


def _aravis():
    import gi

    gi.require_version("Aravis", "0.8")
    from gi.repository import Aravis

    return Aravis


def _libaravis():
    global _lib
    if _lib is None:
        lib = ctypes.CDLL("libaravis-0.8.so.0")
        lib.arv_fake_camera_set_fill_pattern.argtypes = [ctypes.c_void_p, _FILL, ctypes.c_void_p]
        lib.arv_fake_camera_set_fill_pattern.restype = None
        lib.arv_buffer_get_data.restype = ctypes.c_void_p
        lib.arv_buffer_get_data.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_size_t)]
        lib.arv_buffer_get_image_region.argtypes = [ctypes.c_void_p] + [ctypes.POINTER(ctypes.c_int)] * 4
        lib.arv_buffer_get_image_region.restype = None
        lib.arv_buffer_set_timestamp.argtypes = [ctypes.c_void_p, ctypes.c_uint64]
        lib.arv_buffer_set_timestamp.restype = None
        ctypes.pythonapi.PyCapsule_GetPointer.restype = ctypes.c_void_p
        ctypes.pythonapi.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
        _lib = lib
    return _lib


def camera_addresses(names: Sequence[str], base: str = "127.0.0.2") -> dict[str, str]:
    """One loopback address per camera, counting up from ``base``: name -> IPv4 address."""
    import ipaddress

    b = ipaddress.IPv4Address(base)
    if not b.is_loopback:
        raise ValueError(f"twin cameras serve on loopback addresses only (127.x.y.z), got {base!r}")
    return {n: str(b + k) for k, n in enumerate(names)}


def write_truth(path, T_W_R: np.ndarray, t: _dt.datetime) -> None:
    """Write the true pose T_W_R (4, 4) at twin time t to ``path`` atomically (17 float64: the pose
    row by row, then t as Unix seconds): what a HIL run's telemetry records as the truth."""
    import os

    tmp = f"{path}.tmp"
    np.concatenate([np.asarray(T_W_R, float).ravel(), [t.timestamp()]]).astype("<f8").tofile(tmp)
    os.replace(tmp, path)


class TruthReader:
    """The truth of a ``twin serve`` for the run's telemetry (``Backends.truth``): the latest pose
    written by :func:`write_truth` (4, 4); the stow pose of ``plant`` before the first is written."""

    def __init__(self, path, plant=None):
        self.path = path
        self._last = None
        if plant is not None:
            from cabletrack.control.safety import stow_pose

            self._last = stow_pose(plant)

    def __call__(self) -> np.ndarray:
        try:
            v = np.fromfile(self.path, dtype="<f8")
            if v.size == 17:
                self._last = v[:16].reshape(4, 4)
        except OSError:
            pass  # not written yet, or being replaced: the last one read
        return None if self._last is None else self._last.copy()


class Outage(NamedTuple):
    """A camera of the twin switched off at ``start_s`` [s of twin time after its start] for
    ``duration_s`` [s of twin time], then on again (module docstring)."""

    camera: str
    start_s: float
    duration_s: float


def parse_outage(text: str) -> Outage:
    """``CAMERA:START_S:DURATION_S`` (``twin serve --outage``) as an :class:`Outage`; ValueError if not."""
    import math

    cam, start, dur = (text.rsplit(":", 2) + ["", ""])[:3] if text.count(":") >= 2 else ("", "", "")
    try:
        o = Outage(cam.strip(), float(start), float(dur))
    except ValueError:
        o = None
    if o is None or not o.camera or not (math.isfinite(o.start_s) and o.start_s >= 0) \
            or not (math.isfinite(o.duration_s) and o.duration_s > 0):
        raise ValueError(f"--outage must be CAMERA:START_S:DURATION_S (seconds of twin time after its start, "
                         f"START_S >= 0, DURATION_S > 0; e.g. e-low:30:20), got {text!r}")
    return o


def _check_outages(outages: Sequence[Outage], names: Sequence[str]) -> list[Outage]:
    out = sorted((Outage(*o) for o in outages), key=lambda o: (o.camera, o.start_s))
    for k, o in enumerate(out):
        if o.camera not in names:
            raise ValueError(f"--outage: unknown camera {o.camera!r}; the twin serves {list(names)}")
        if k and out[k - 1].camera == o.camera and out[k - 1].start_s + out[k - 1].duration_s >= o.start_s:
            raise ValueError(f"--outage: the outages of {o.camera!r} at {out[k - 1].start_s:g} s and "
                             f"{o.start_s:g} s overlap (a camera is switched on before it is switched off again)")
    return sorted(out, key=lambda o: o.start_s)


class FakeCamera:
    """One GigE Vision camera in this process (Aravis' GvFakeCamera) on ``address``, whose frames are
    ``fill(x0, y0, w, h, bits) -> (h, w) uint8 | uint16`` [DN] (bits: 8 for Mono8, 16 for Mono16)
    for the client's window, or ``(image, t_ns)``: then the frame's device timestamp is t_ns (when
    it was exposed: Unix time [ns]) instead of the moment it is sent. serial: the DeviceSerialNumber (< 16 characters); sensor: (W, H) [px].
    Counters: ``frames`` filled, ``fill_errors`` (the frame is sent black), ``last_error``;
    ``first_fill_ns``, ``last_fill_ns``: when the first and the last frame were filled (Unix [ns],
    None before the first). :meth:`close` stops the camera: its thread is joined, its sockets closed."""

    def __init__(self, address: str, serial: str, fill: Callable[..., np.ndarray], *, sensor=None):
        A, lib = _aravis(), _libaravis()
        self.address, self.serial, self._fill = address, serial[:15], fill
        self.frames = self.fill_errors = 0
        self.last_error = ""
        self.first_fill_ns = self.last_fill_ns = None
        self._gv = A.GvFakeCamera.new(address, self.serial)
        if self._gv is None or not self._gv.is_running():
            raise OSError(f"cannot serve a GigE Vision camera on {address}: no interface has that address "
                          f"(inside `unshare -n`: ip link set lo up; ip addr add {address}/32 dev lo)")
        fake = self._gv.get_fake_camera()
        if sensor is not None:
            fake.write_register(_SENSOR_WIDTH_REG, int(sensor[0]))
            fake.write_register(_SENSOR_HEIGHT_REG, int(sensor[1]))
        self._cb = _FILL(self._on_fill)  # kept: the C side holds only the pointer
        ptr = ctypes.pythonapi.PyCapsule_GetPointer(fake.__gpointer__, None)
        lib.arv_fake_camera_set_fill_pattern(ptr, self._cb, None)
        self._fake = fake

    def _on_fill(self, buf, _data, _exposure_us, _gain, pixel_format) -> None:
        lib = _lib
        self.last_fill_ns = _time.time_ns()
        if self.first_fill_ns is None:
            self.first_fill_ns = self.last_fill_ns
        x, y, w, h = (ctypes.c_int() for _ in range(4))
        lib.arv_buffer_get_image_region(buf, ctypes.byref(x), ctypes.byref(y), ctypes.byref(w), ctypes.byref(h))
        bits = 16 if pixel_format == _MONO16 else 8
        dtype = np.uint16 if bits == 16 else np.uint8
        n = w.value * h.value
        t_ns = None
        try:
            img = self._fill(x.value, y.value, w.value, h.value, bits)
            if isinstance(img, tuple):
                img, t_ns = img
            img = np.ascontiguousarray(img, dtype=dtype)
            if img.shape != (h.value, w.value):
                raise ValueError(f"fill gave shape {img.shape}, the window is {(h.value, w.value)}")
            self.frames += 1
        except Exception as err:  # never into the C thread: a black frame, and the error kept
            self.fill_errors += 1
            self.last_error = str(err)
            img = np.zeros(n, dtype)
        # the buffer's size field is the received size (0 here): copy the window's bytes
        ctypes.memmove(lib.arv_buffer_get_data(buf, None), img.ctypes.data, n * img.itemsize)
        if t_ns is not None:
            lib.arv_buffer_set_timestamp(buf, int(t_ns))

    def close(self) -> None:
        """Stop serving: the last reference to the GvFakeCamera goes, and its finalizer joins the
        camera's thread (PyGObject lets go of the GIL meanwhile, so a fill under way finishes) and
        closes its GVCP and GVSP sockets: the address is silent."""
        self._gv = self._fake = None


class TwinServer:
    """The twin's cameras (and drives) behind the protocols (module docstring).

    plant: Plant; start: timezone-aware start of the twin's time; speed: twin time per wall time [1];
    cameras: names (default all); base_address: the first camera's address; seed: the twin's seed
    (``run``'s); hours: how long the twin's world is sampled (wind, temperature) [h]; truth_path: a
    file the true pose is written to after every move (:func:`write_truth`), or None; canopen: a
    ``CanopenConfig`` (or its dict) to serve the winches on, or None (no drives served); outages:
    :class:`Outage` s (a camera switched off and on again; module docstring).
    Attributes: world, clock, images (TwinImages: the renderer), drives (TwinDrives), cameras
    (name -> FakeCamera, None while the camera is out), addresses (name -> address), clock_started_unix
    (the twin's time 0 on the wall clock, Unix [s]), outage_log (one
    dict per outage begun: camera, start_s, duration_s, and Unix times [s]: ``down`` (switched off),
    ``last_frame`` (its last frame filled before), ``up`` (switched on again, None until then),
    ``first_frame`` (the new camera's first frame filled: a client connected and triggered it))."""

    def __init__(self, plant, start: _dt.datetime, *, speed: float = 1.0, cameras: Sequence[str] | None = None,
                 base_address: str = "127.0.0.2", seed: int = 0, hours: float = 24.0, truth_path=None,
                 canopen=None, outages: Sequence[Outage] = ()):
        from cabletrack.sim.render import SensorModel

        from .backends import ScaledClock
        from .twin import TwinDrives, TwinWorld
        from .twin_images import TwinImages

        names = list(cameras) if cameras else [c.name for c in plant.cameras]
        self.outages = _check_outages(outages, names)
        self.plant = plant
        self.world = TwinWorld(plant, start, start + _dt.timedelta(hours=hours), plant.controller.step_s, seed=seed)
        self.clock = ScaledClock(start, speed)
        self.images = TwinImages(self.world, names, 1.0, roi_margin_px=0)
        # the drives move in the run's time: over CANopen the TIME object sets their clock
        from .backends import SourceClock

        self.drive_clock = SourceClock(start) if canopen is not None else self.clock
        # behind CANopen the drive nodes are the servos (their profile generators); else the twin's own
        self.drives = TwinDrives(self.world, self.drive_clock, ideal=canopen is not None)
        self.drive_server = None
        self.truth_path = truth_path
        inner = self.drives.command

        def command(time, lengths_m):  # the drives moved the true receiver
            inner(time, lengths_m)
            if truth_path is not None:  # for the run's telemetry
                write_truth(truth_path, self.world.T_W_R, self.clock.now())
            with self._cond:  # frames rendered ahead are stale
                self._ready.clear()
                self._gen += 1

        self.drives.command = command
        if truth_path is not None:
            write_truth(truth_path, self.world.T_W_R, start)
        self._sensors = {8: SensorModel(bit_depth=8), 16: SensorModel(bit_depth=12)}
        self.addresses = camera_addresses(names, base_address)
        self._lock = threading.Lock()
        self._cond = threading.Condition()
        self._wanted: dict[int, tuple] = {}  # camera -> the window (x0, y0, w, h, bits) it reads out
        self._ready: dict[int, tuple] = {}  # camera -> (window, image) rendered ahead
        self._last: dict[int, tuple] = {}  # camera -> (window, image, t_ns) served last
        self._gen = 0  # counts the receiver's moves
        self.stale = 0
        self._stop = threading.Event()
        self.served = self.rendered_in_fill = self.waited = 0
        self.fill_wait_s = 1.0  # the longest a trigger waits for the render round under way [s]
        self.cameras: dict[str, FakeCamera | None] = {}
        self._names = names
        self._frames_before: dict[str, int] = {n: 0 for n in names}  # frames of a camera's earlier lives
        self._fill_errors_before: dict[str, int] = {n: 0 for n in names}
        self.outage_log: list[dict] = []
        try:
            if canopen is not None:  # each winch a CiA 402 node on the bus, around the twin's drives
                from .canopen import serve_twin_drives

                self.drive_server = serve_twin_drives(canopen, plant, self.drives, clock=self.drive_clock)
            for n in names:
                self.cameras[n] = self._new_camera(n)
        except Exception:
            self.close()
            raise
        self.clock.restart()
        self.clock_started_unix = _time.time()  # the twin's time 0 on the wall clock
        self._renderer = threading.Thread(target=self._render_loop, name="twin renderer", daemon=True)
        self._renderer.start()
        self._switcher = None
        if self.outages:
            self._switcher = threading.Thread(target=self._outage_loop, name="twin outages", daemon=True)
            self._switcher.start()

    def _new_camera(self, name: str) -> FakeCamera:
        i = self._names.index(name)
        m = self.images._models[i]
        return FakeCamera(self.addresses[name], name, self._filler(i), sensor=(m.width, m.height))

    def switch_off(self, name: str) -> dict:
        """Stop camera ``name``'s GvFakeCamera (its address goes silent); its log entry."""
        i = self._names.index(name)
        cam = self.cameras[name]
        if cam is None:
            raise ValueError(f"camera {name!r} is already switched off")
        self.cameras[name] = None
        cam.close()
        with self._cond:  # a power-cycled camera keeps no frame: nothing rendered before is served after
            for d in (self._wanted, self._ready, self._last):
                d.pop(i, None)
        self._frames_before[name] += cam.frames
        self._fill_errors_before[name] += cam.fill_errors
        entry = {"camera": name, "down": _time.time(), "twin_down_s": self._twin_s(),
                 "last_frame": None if cam.last_fill_ns is None else cam.last_fill_ns * 1e-9,
                 "up": None, "twin_up_s": None, "first_frame": None, "_cam": None}
        self.outage_log.append(entry)
        return entry

    def switch_on(self, name: str, entry: dict | None = None) -> None:
        """Start a new GvFakeCamera for ``name`` on its address (a camera's power-on state)."""
        if self.cameras.get(name) is not None:
            raise ValueError(f"camera {name!r} is switched on already")
        cam = self._new_camera(name)
        self.cameras[name] = cam
        if entry is not None:
            entry.update(up=_time.time(), twin_up_s=self._twin_s(), _cam=cam)

    def _twin_s(self) -> float:
        return (self.clock.now() - self.clock.start).total_seconds()

    def _outage_loop(self) -> None:
        """Switch the cameras off and on at their outages' twin times."""
        todo = sorted([(o.start_s, 0, o) for o in self.outages] + [(o.start_s + o.duration_s, 1, o)
                                                                    for o in self.outages])
        entries: dict[Outage, dict] = {}
        for at_s, on, o in todo:
            while not self._stop.is_set() and (left := at_s - self._twin_s()) > 0:
                self._stop.wait(min(left / self.clock.speed, 0.5))
            if self._stop.is_set():
                return
            try:
                if on:
                    self.switch_on(o.camera, entries.get(o))
                else:
                    entries[o] = self.switch_off(o.camera)
                    entries[o].update(start_s=o.start_s, duration_s=o.duration_s)
            except Exception as err:  # kept for the stats: the switcher goes on with the next
                entries.setdefault(o, {"camera": o.camera, "start_s": o.start_s, "duration_s": o.duration_s})
                if entries[o] not in self.outage_log:
                    self.outage_log.append(entries[o])
                entries[o]["error"] = f"{type(err).__name__}: {err}"

    def _filler(self, i: int):
        def fill(x0, y0, w, h, bits):
            key = (x0, y0, w, h, bits)
            with self._cond:
                ready = self._ready.get(i)
                self._wanted[i] = key  # what this camera reads out: the renderer keeps it fresh
                self._cond.notify_all()
                if (ready is None or ready[0] != key) and self._last.get(i, (None,))[0] == key:
                    # the receiver moved and the renderer is at it (a render round after every move of
                    # the drives): wait for it rather than serve the frame of before the move again,
                    # whose timestamp the client has grouped already (dropped as late: no frame set).
                    # Bounded well below the client's GVCP timeout (5 tries of 0.5 s), which this
                    # thread also answers
                    end = _time.monotonic() + self.fill_wait_s
                    while not self._stop.is_set() and (left := end - _time.monotonic()) > 0:
                        ready = self._ready.get(i)
                        if ready is not None and ready[0] == key:
                            self.waited += 1
                            break
                        self._cond.wait(min(left, 0.05))
                    ready = self._ready.get(i)
                if ready is not None and ready[0] == key:
                    del self._ready[i]  # taken: the renderer makes the next one
                    self._last[i] = ready
                    self.served += 1
                    return ready[1], ready[2]
                last = self._last.get(i)
                if last is not None and last[0] == key:
                    # the next one is not rendered yet: the last again, rather than keep this thread
                    # (it also answers GVCP: a long render here times the client's commands out)
                    self.stale += 1
                    return last[1], last[2]
            self.rendered_in_fill += 1  # a new window (or the first frame): render it now
            img, t_ns = self._render(i, key)
            with self._cond:
                self._last[i] = (key, img, t_ns)
            return img, t_ns

        return fill

    def _render(self, i: int, key, pose=None) -> tuple[np.ndarray, int]:
        """The window ``key`` of camera i at ``pose`` = (T_W_R, twin time, Unix ns) or the true pose
        now: (image, the moment of the pose [ns])."""
        x0, y0, w, h, bits = key
        T, t, t_ns = pose if pose is not None else (self.world.T_W_R.copy(), self.clock.now(), _time.time_ns())
        with self._lock:  # the world's generator is not thread-safe
            seed = int(self.world.rng_sensor.integers(2**31))
            img, _, _ = self.images.render(i, T, t, seed, window=(x0, y0, w, h), sensor=self._sensors[bits])
        return img, t_ns

    def _render_loop(self) -> None:
        """Render each camera's next frame ahead of its trigger, so that the fake camera's thread (which
        also answers GVCP) only copies pixels: a frame is the true pose at most one frame old."""
        while not self._stop.is_set():
            with self._cond:
                todo = [(i, k) for i, k in self._wanted.items() if i not in self._ready]
                if not todo:
                    self._cond.wait(0.05)
                    continue
                gen = self._gen
            # one round: every camera at one instant's pose (a trigger), stamped with that instant
            pose = (self.world.T_W_R.copy(), self.clock.now(), _time.time_ns())
            for i, key in todo:
                img, t_ns = self._render(i, key, pose)
                with self._cond:
                    if gen != self._gen:  # the receiver moved meanwhile: this round is stale
                        break
                    self._ready[i] = (key, img, t_ns)
                    self._cond.notify_all()  # a fill may be waiting for it

    def _outages(self) -> list[dict]:
        out = []
        for e in self.outage_log:
            cam = e.get("_cam")
            first = None if cam is None or cam.first_fill_ns is None else cam.first_fill_ns * 1e-9
            out.append({**{k: v for k, v in e.items() if k != "_cam"}, "first_frame": first})
        return out

    def stats(self) -> dict:
        """Counts: per camera (frames filled over all its lives, fill errors, ``up``, how many
        ``outages`` it had), the renderer's, the outages' log, the CAN traffic."""
        can = {} if self.drive_server is None else {"can": self.drive_server.traffic()}
        cams = {}
        for n in self._names:
            c = self.cameras.get(n)
            cams[n] = {"address": self.addresses[n], "frames": self._frames_before[n] + (c.frames if c else 0),
                       "fill_errors": self._fill_errors_before[n] + (c.fill_errors if c else 0),
                       "last_error": c.last_error if c else "", "up": c is not None,
                       "outages": sum(e["camera"] == n for e in self.outage_log)}
        return {**can, "cameras": cams, "outages": self._outages(),
                "rendered": self.images.rendered, "render_s": round(self.images.render_s, 3),
                "served_ahead": self.served, "served_again": self.stale, "rendered_in_fill": self.rendered_in_fill,
                "waited_for_render": self.waited}

    def close(self) -> None:
        self._stop.set()
        if self.drive_server is not None:
            self.drive_server.close()
            self.drive_server = None
        switcher = getattr(self, "_switcher", None)
        if switcher is not None:
            switcher.join(timeout=10.0)
        for n, c in self.cameras.items():
            if c is not None:
                c.close()
                self._frames_before[n] += c.frames
                self._fill_errors_before[n] += c.fill_errors
        self.cameras = {}


def serve(server: TwinServer, stop: threading.Event, *, on_ready=None, period_s: float = 0.5) -> None:
    """Run until ``stop`` is set (the CLI's SIGTERM); on_ready() once the cameras are up."""
    if on_ready is not None:
        on_ready()
    while not stop.wait(period_s):
        pass
    _time.sleep(0)

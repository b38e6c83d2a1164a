"""The winch drives over CANopen: :class:`CiA402Drives`, the runtime's ``Drives`` on a python-can bus
with one CiA 402 servo drive per cable.

Start-up (:meth:`CiA402Drives.start`, called by the constructor), per drive: NMT enter
PRE-OPERATIONAL and wait for its heartbeat (a drive that does not answer within ``start_timeout_ms``
is an error naming it); check the device type (CiA 402) and the encoder resolution (0x608F against
``encoder_counts_per_rev``); write the producer heartbeat time (0x1017), the mode (0x6060), the
software position limits (0x607D, the plant's cable length range in counts), the profile velocity
and accelerations (0x6081/0x6083/0x6084/0x6085, the plant's winch limits); map the PDOs by SDO
(RPDO1: controlword + target position; TPDO1: statusword + position actual; TPDO2: tension +
velocity actual; TPDOs on every SYNC; the other PDOs disabled); NMT start; then the CiA 402 walk
(shutdown, switch on, enable operation) with the target set to the actual position first, so that
enabling does not move the drum.

One bus round (:meth:`command`, and :meth:`feedback` when the run's clock moved since the last
round): TIME (the run's time), the RPDOs (PP: controlword with bit 4 "new set-point" + target;
CSP: the target), SYNC, then every drive's TPDO1 and TPDO2; in PP the set-point bit is cleared
again (a second RPDO per drive) for the next set-point's rising edge.

Health:

- heartbeat consumer: a drive whose last heartbeat is older than ``heartbeat_timeout_ms`` (wall
  time) or reports another NMT state than OPERATIONAL is lost; while one is lost :meth:`feedback`
  returns the last complete feedback, whose time no longer advances: the drive watchdog raises
  "no feedback" (ESTOP) once it is older than the run's ``timeouts.drive_s`` (at least a control
  period). A round whose TPDOs do not all arrive within ``sync_timeout_ms`` does the same.
- EMCY consumer and statusword: an active EMCY or a statusword in FAULT is the feedback's ``fault``
  text (naming the cable, the node, the code): the drive watchdog's ESTOP at the next cycle.
- set-points are checked before they are sent: a length outside the plant's cable range (the
  drives' software limits), a step faster than the winch's speed plus ``speed_margin`` (the
  drive's profile velocity, the winch speed, limits the motion itself: the inner tension loop's
  corrections on top of a slew at full speed ask a few per cent more) (over the time since the previous
  set-point, at least 0.1 s, as the twin's drives; the first after a start or a reset from the
  drums' measured position and its time), or drives that are not all enabled: the whole
  set is refused (nothing is sent; the drives hold the previous one), counted and recorded as an
  event (:attr:`CiA402Drives.events`, :meth:`take_events`), never clamped.
- an operator reset: :meth:`fault_reset` (fault reset, NMT start of a drive that rebooted, the walk
  to OPERATION ENABLED); :class:`DriveResetChannel` does it when the cycle takes a ``reset``, and a
  :meth:`quick_stop` when it takes an ``estop``.
"""

from __future__ import annotations

import datetime as _dt
import math
import threading
import time as _time
from dataclasses import dataclass

import can
import numpy as np
from canopen import RemoteNode
from canopen.emcy import EmcyError
from canopen.nmt import NmtError
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from cabletrack.runtime.backends import DriveFeedback
from cabletrack.runtime.operator import OperatorChannel, OperatorRequest
from cabletrack.runtime.states import Command

from . import cia402
from .bus import connect, time_payload
from .cia402 import CW, CW_CHANGE_IMMEDIATELY, CW_NEW_SETPOINT, DriveState as S
from .config import CanopenConfig
from .encoder import DrumEncoder
from .od import DEVICE_TYPE, MODE_CSP, MODE_PP, PDO_MAPPING, PDO_NOT_VALID, winch_od

__all__ = ["CiA402Drives", "DriveEvent", "DriveResetChannel", "CanopenError", "MIN_STEP_S"]

MIN_STEP_S = 0.1  # the speed check's shortest time between set-points (the tension loop's re-commands) [s]
_SDO_ERRORS = (SdoAbortedError, SdoCommunicationError)


class CanopenError(ValueError):
    """The CANopen drives cannot be used (a drive missing, misconfigured or refusing); the message
    names the cable, the node and what was expected."""


@dataclass(frozen=True)
class DriveEvent:
    """Something the drives did that the operator should see. time: the run's time; kind:
    'refused' (a set-point set not sent), 'heartbeat-lost', 'heartbeat-back', 'emcy', 'fault-reset',
    'quick-stop', 'no-feedback' (a round's TPDOs missing); cable: '' for all; message."""

    time: _dt.datetime
    kind: str
    cable: str
    message: str


class _Drive:
    def __init__(self, cable: str, node: RemoteNode):
        self.cable, self.node = cable, node
        self.hb_wall: float | None = None  # monotonic time of the last heartbeat [s]
        self.hb_state = 0
        self.alive = False
        self.sw = 0
        self.pos = 0
        self.vel = 0
        self.tension = math.nan
        self.got = [0, 0]  # the round each of TPDO1, TPDO2 last arrived in
        self.emcy: list[EmcyError] = []
        self.walk: list[tuple[int, int]] = []  # (controlword, statusword) of the last walk

    @property
    def name(self) -> str:
        return f"cable {self.cable} (node {self.node.id})"

    @property
    def state(self) -> S | None:
        return cia402.state_from_statusword(self.sw)


class CiA402Drives:
    """The winches as CiA 402 drives on a CANopen bus (module docstring); implements ``Drives``.

    config: the ``[canopen]`` section (:class:`CanopenConfig`); plant: the nominal Plant (cables, drum
    radius, cable length range, winch speed and acceleration); clock: the run's clock (feedback is
    stamped with its time; the TIME object carries it to the drives).

    Attributes: cables, node_ids ({cable: id}), counts_per_m [1/m], events (DriveEvent list),
    refused (set-point sets refused), rounds (bus rounds), network (the CountingNetwork)."""

    def __init__(self, config: CanopenConfig, plant, clock, *, start: bool = True):
        cfg = config if isinstance(config, CanopenConfig) else CanopenConfig.model_validate(config)
        if not plant.has_cable_robot:
            raise CanopenError(f"plant {plant.name!r} has no cable robot: no winch drives to drive")
        self.cfg, self.plant, self.clock = cfg, plant, clock
        self.cables = tuple(c.name for c in plant.cables)
        try:
            self.node_ids = cfg.ids_for(self.cables)
        except ValueError as err:
            raise CanopenError(str(err)) from None
        self.cpr = int(cfg.encoder_counts_per_rev)
        self.encoder = DrumEncoder(plant, self.cpr)
        self.counts_per_m = self.encoder.counts_per_m_outer  # speed limits in counts: the outer layer
        self.length_min_m, self.length_max_m = float(plant.cable.length_min_m), float(plant.cable.length_max_m)
        self.v_max = float(plant.winch.max_speed_m_s)
        self.a_max = float(plant.winch.max_accel_m_s2)
        self.mode = MODE_CSP if cfg.mode == "csp" else MODE_PP
        self.events: list[DriveEvent] = []
        self.refused = 0
        self.rounds = 0
        self.incomplete_rounds = 0
        self._lock = threading.Condition()
        self._io = threading.RLock()  # one bus round or SDO sequence at a time
        self._round = 0
        self._t_round: _dt.datetime | None = None
        self._complete = False
        self._last_fb: DriveFeedback | None = None
        self._L_last: np.ndarray | None = None
        self._t_last: _dt.datetime | None = None
        self._targets = np.zeros(len(self.cables), dtype=np.int64)
        self._closed = False
        self._hb_task = None
        self.network = connect(cfg.bus_kwargs())
        self.drives: list[_Drive] = []
        try:
            for cable in self.cables:
                nid = self.node_ids[cable]
                node = RemoteNode(nid, winch_od(nid))
                node.sdo.RESPONSE_TIMEOUT = cfg.sdo_timeout_ms / 1000
                self.network.add_node(node)
                d = _Drive(cable, node)
                node.nmt.add_heartbeat_callback(self._heartbeat(d))
                node.emcy.add_callback(self._emcy(d))
                self.drives.append(d)
            if start:
                self.start()
        except Exception:
            self.network.disconnect()
            raise

    # --- callbacks (the bus's receive thread) ------------------------------------------------------
    def _heartbeat(self, d: _Drive):
        def on(state: int) -> None:
            with self._lock:
                d.hb_wall, d.hb_state = _time.monotonic(), state
        return on

    def _emcy(self, d: _Drive):
        def on(err: EmcyError) -> None:
            with self._lock:
                if err.code & 0xFF00 == 0:
                    d.emcy.clear()
                else:
                    d.emcy.append(err)
                    self.events.append(DriveEvent(self._now(), "emcy", d.cable,
                                                  f"{d.name}: EMCY 0x{err.code:04X} ({err.get_desc()}), "
                                                  f"error register 0x{err.register:02X}"))
        return on

    def _tpdo(self, d: _Drive, k: int):
        def on(pdo_map) -> None:
            with self._lock:
                for var in pdo_map.map:
                    if not var.length:
                        continue
                    if var.index == 0x6041:
                        d.sw = int(var.raw)
                    elif var.index == 0x6064:
                        d.pos = int(var.raw)
                    elif var.index == 0x606C:
                        d.vel = int(var.raw)
                    elif var.index == 0x2100:
                        d.tension = float(var.raw)
                d.got[k] = self._round
                self._lock.notify_all()
        return on

    def _now(self) -> _dt.datetime:
        return self.clock.now()

    # --- start-up ---------------------------------------------------------------------------------------
    def start(self) -> None:
        """NMT, configuration, PDO mapping and the walk to OPERATION ENABLED of every drive (module
        docstring); then one bus round. Raises CanopenError naming a drive that does not answer or
        does not fit."""
        with self._io:
            timeout = self.cfg.start_timeout_ms / 1000
            mid = self.cfg.master_node_id
            if mid and self._hb_task is None:  # the master's own heartbeat (OPERATIONAL), for the drives' consumers
                self._hb_task = self.network.send_periodic(0x700 + mid, [5], self.cfg.heartbeat_ms / 1000)
            for d in self.drives:
                d.node.nmt.send_command(0x80)  # enter PRE-OPERATIONAL (from any state)
            for d in self.drives:
                try:
                    d.node.nmt.wait_for_heartbeat(timeout)
                except NmtError:
                    raise CanopenError(f"{d.name}: no heartbeat within {timeout:g} s on {self.cfg.interface} "
                                       f"{self.cfg.channel!r}; is the drive powered and its node id right?") from None
            for d in self.drives:
                self._configure(d)
            for d in self.drives:
                d.node.nmt.send_command(0x01)  # start: PDOs flow
            for d in self.drives:
                self._wait_operational(d, timeout)
                d.alive = True  # (the consumer's verdict from the next feedback on)
            for d in self.drives:
                self._enable(d)
            self._bus_round(self._now(), rpdo=False)
            self._reference()

    def counts_of_length(self, length_m):
        """Encoder counts [1] (float, ...) of paid-out lengths [m] (...): the drum's angle, layers and all."""
        return self.encoder.counts_of_length(length_m)

    def length_of_counts(self, counts):
        """Paid-out lengths [m] (...) of encoder counts (...): the inverse of counts_of_length."""
        return self.encoder.length_of_counts(counts)

    def _reference(self) -> None:
        """The speed check's reference after a start or a reset: where the drums are, when measured."""
        with self._lock:
            if self._complete:
                self._L_last = self.length_of_counts(np.array([d.pos for d in self.drives], float))
                self._t_last = self._t_round
            else:
                self._L_last = self._t_last = None

    def _wait_operational(self, d: _Drive, timeout: float) -> None:
        """Wait for a heartbeat that reports OPERATIONAL (the NMT start took effect)."""
        t0 = _time.monotonic()
        with self._lock:
            d.hb_state = 0  # only a heartbeat after the start counts
            while d.hb_state != 5:
                left = timeout - (_time.monotonic() - t0)
                if left <= 0:
                    raise CanopenError(f"{d.name}: no heartbeat in OPERATIONAL within {timeout:g} s of the NMT start")
                self._lock.wait(min(left, 0.05))

    def _sdo(self, d: _Drive, index: int, sub: int | None = None, value=None):
        var = d.node.sdo[index] if sub is None else d.node.sdo[index][sub]
        try:
            if value is None:
                return var.raw
            var.raw = value
        except _SDO_ERRORS as err:
            what = f"0x{index:04X}" + (f":{sub}" if sub is not None else "")
            raise CanopenError(f"{d.name}: SDO {'read of' if value is None else f'write of {value!r} to'} {what} "
                               f"failed: {err}") from None

    def _configure(self, d: _Drive) -> None:
        dev = self._sdo(d, 0x1000)
        if dev & 0xFFFF != DEVICE_TYPE & 0xFFFF:
            raise CanopenError(f"{d.name}: device type 0x{dev:08X} is not a CiA 402 drive (0x....0192)")
        inc, rev = self._sdo(d, 0x608F, 1), self._sdo(d, 0x608F, 2)
        if rev == 0 or inc / rev != self.cpr:
            raise CanopenError(f"{d.name}: the drive's encoder resolution is {inc}/{rev} increments per revolution "
                               f"(0x608F); canopen.encoder_counts_per_rev is {self.cpr}")
        cpm = self.counts_per_m
        self._sdo(d, 0x1017, None, int(self.cfg.heartbeat_ms))
        mid = self.cfg.master_node_id
        try:  # the drive's consumer of the master's heartbeat (0: off; a drive without 0x1016 is fine then)
            d.node.sdo[0x1016][1].raw = (mid << 16 | int(self.cfg.heartbeat_timeout_ms)) if mid else 0
        except _SDO_ERRORS as err:
            if mid:
                raise CanopenError(f"{d.name}: cannot set the consumer heartbeat time (0x1016) for the master's "
                                   f"heartbeat (canopen.master_node_id = {mid}): {err}") from None
        self._sdo(d, 0x6060, None, self.mode)
        self._sdo(d, 0x607D, 1, int(math.floor(self.counts_of_length(self.length_min_m))))
        self._sdo(d, 0x607D, 2, int(math.ceil(self.counts_of_length(self.length_max_m))))
        self._sdo(d, 0x6081, None, int(round(self.v_max * cpm)))
        self._sdo(d, 0x6083, None, int(round(self.a_max * cpm)))
        self._sdo(d, 0x6084, None, int(round(self.a_max * cpm)))
        self._sdo(d, 0x6085, None, int(round(10 * self.a_max * cpm)))
        node, nid, used = d.node, d.node.id, set()
        try:
            for kind, n, base, entries in PDO_MAPPING:
                m = (node.rpdo if kind == "rpdo" else node.tpdo)[n]
                m.clear()
                for index, sub, bits in entries:
                    m.add_variable(index, sub, bits)
                m.cob_id = base + nid
                m.trans_type = (255 if self.mode == MODE_PP else 1) if kind == "rpdo" else 1
                m.enabled = True
                m.save()
                used.add((kind, n))
                if kind == "tpdo":
                    m.callbacks.clear()
                    m.add_callback(self._tpdo(d, n - 1))
            for kind, com0, base0 in (("rpdo", 0x1400, 0x200), ("tpdo", 0x1800, 0x180)):
                for n in range(1, 5):
                    if (kind, n) not in used:
                        node.sdo[com0 + n - 1][1].raw = (base0 + 0x100 * (n - 1) + nid) | PDO_NOT_VALID
        except _SDO_ERRORS as err:
            raise CanopenError(f"{d.name}: mapping the PDOs by SDO failed: {err}") from None

    def _read_state(self, d: _Drive) -> S | None:
        d.sw = int(self._sdo(d, 0x6041))
        return d.state

    def _enable(self, d: _Drive) -> bool:
        """The walk to OPERATION ENABLED (target := actual first); False if the drive is in FAULT or
        does not follow (an event says which)."""
        d.walk = []
        state = self._read_state(d)
        if state in (S.FAULT, S.FAULT_REACTION_ACTIVE):
            return False
        self._targets[self.drives.index(d)] = pos = int(self._sdo(d, 0x6064))
        self._sdo(d, 0x607A, None, pos)
        for cw in cia402.path_to_enabled(state):
            self._sdo(d, 0x6040, None, cw)
            want = cia402.next_state(state, cia402.decode_controlword(cw))
            t0 = _time.monotonic()
            while (state := self._read_state(d)) is not want and _time.monotonic() - t0 < 1.0:
                _time.sleep(0.005)
            d.walk.append((cw, d.sw))
            if state is not want:
                self.events.append(DriveEvent(self._now(), "refused", d.cable,
                                              f"{d.name}: controlword 0x{cw:04X} left the drive in {state} "
                                              f"(statusword 0x{d.sw:04X}), expected {want.value}"))
                return False
        return True

    # --- bus rounds --------------------------------------------------------------------------------------
    def _alive(self, d: _Drive, now_wall: float) -> bool:
        return (d.hb_wall is not None and now_wall - d.hb_wall <= self.cfg.heartbeat_timeout_ms / 1000
                and d.hb_state == 5)

    def _send_rpdo(self, d: _Drive, k: int, cw: int) -> None:
        m = d.node.rpdo[1]
        m[0x6040].raw = cw
        m[0x607A].raw = int(self._targets[k])
        m.transmit()

    def _bus_round(self, t: _dt.datetime, *, rpdo: bool, new_setpoint: bool = False) -> bool:
        """TIME, the RPDOs (``rpdo``), SYNC, the TPDOs of every drive; True when all arrived."""
        with self._io:
            with self._lock:
                self._round += 1
                r = self._round
            net = self.network
            enable = CW.ENABLE_OPERATION
            try:
                net.send_message(0x100, time_payload(t))
                if rpdo:
                    for k, d in enumerate(self.drives):
                        cw = enable | (CW_NEW_SETPOINT | CW_CHANGE_IMMEDIATELY if self.mode == MODE_PP and new_setpoint else 0)
                        self._send_rpdo(d, k, cw)
                net.sync.transmit()
            except (can.CanError, OSError, RuntimeError) as err:
                # the bus is gone: no feedback (the watchdog's ESTOP), never an exception into the cycle
                self.rounds += 1
                self.incomplete_rounds += 1
                self._t_round, self._complete = t, False
                self.events.append(DriveEvent(t, "no-feedback", "", f"the bus refused a frame: {err}"))
                return False
            deadline = _time.monotonic() + self.cfg.sync_timeout_ms / 1000
            with self._lock:
                # wait for the drives that are alive only: a lost one would cost the timeout every round
                now_wall = _time.monotonic()
                waited = [d for d in self.drives if self._alive(d, now_wall)]
                while not all(min(d.got) >= r for d in waited):
                    left = deadline - _time.monotonic()
                    if left <= 0:
                        break
                    self._lock.wait(left)
                complete = all(min(d.got) >= r for d in self.drives)
            if rpdo and self.mode == MODE_PP and new_setpoint:
                try:
                    for k, d in enumerate(self.drives):
                        self._send_rpdo(d, k, enable | CW_CHANGE_IMMEDIATELY)  # bit 4 back to 0: the next edge
                except (can.CanError, OSError, RuntimeError):
                    complete = False
            self.rounds += 1
            self._t_round = t
            if not complete:
                self.incomplete_rounds += 1
                missing = [d.cable for d in self.drives if min(d.got) < r]
                self.events.append(DriveEvent(t, "no-feedback", "", f"no TPDOs from cable(s) {missing} within "
                                                                    f"{self.cfg.sync_timeout_ms} ms of the SYNC"))
            self._complete = complete
            return complete

    # --- Drives ------------------------------------------------------------------------------------------
    def _refuse(self, t: _dt.datetime, why: str) -> None:
        self.refused += 1
        self.events.append(DriveEvent(t, "refused", "", f"set-points refused (not sent): {why}"))

    def command(self, time: _dt.datetime, lengths_m: np.ndarray) -> None:
        """Send cable length set-points (n_cables,) [m] for ``time`` after the checks of the module
        docstring (a refused set is an event; nothing is sent)."""
        if self._closed:
            return self._refuse(time, "the CANopen drives are closed")
        L = np.asarray(lengths_m, dtype=float)
        n = len(self.cables)
        if L.shape != (n,) or not np.all(np.isfinite(L)):
            return self._refuse(time, f"expected {n} finite lengths [m], got shape {L.shape}")
        now_wall = _time.monotonic()
        with self._lock:
            lost = [d.name for d in self.drives if not self._alive(d, now_wall)]
            off = [f"{d.name} in {d.state.value if d.state else f'statusword 0x{d.sw:04X}'}"
                   for d in self.drives if d.state is not S.OPERATION_ENABLED]
        if lost or off:
            return self._refuse(time, "drives not ready: " + "; ".join(
                ([f"lost: {', '.join(lost)}"] if lost else []) + off))
        out = np.flatnonzero((L < self.length_min_m) | (L > self.length_max_m))
        if len(out):
            return self._refuse(time, "outside the cable range [{:g}, {:g}] m: ".format(self.length_min_m, self.length_max_m)
                                + ", ".join(f"{self.cables[k]} {L[k]:.4f} m" for k in out))
        if self._L_last is not None:
            dt = max((time - self._t_last).total_seconds(), MIN_STEP_S)
            v = np.abs(L - self._L_last) / dt
            v_ok = self.v_max * (1 + self.cfg.speed_margin)
            fast = np.flatnonzero(v > v_ok * (1 + 1e-9) + 1e-12)
            if len(fast):
                return self._refuse(time, f"faster than the winch speed {self.v_max:g} m/s "
                                    f"(+{100 * self.cfg.speed_margin:g} %): "
                                    + ", ".join(f"{self.cables[k]} {v[k]:.4g} m/s ({L[k] - self._L_last[k]:+.4f} m "
                                                f"in {dt:.3g} s)" for k in fast))
        self._targets = np.round(self.counts_of_length(L)).astype(np.int64)
        self._bus_round(time, rpdo=True, new_setpoint=True)
        self._L_last, self._t_last = L, time

    def feedback(self) -> DriveFeedback | None:
        """The latest feedback (module docstring): a bus round first when the run's clock moved since
        the last one; while a drive is lost or a round incomplete, the last complete feedback (its
        time stays) with the current faults."""
        if self._closed:
            return self._last_fb
        now = self._now()
        if self._t_round is None or now > self._t_round:
            csp = self.mode == MODE_CSP and all(d.state is S.OPERATION_ENABLED for d in self.drives)
            self._bus_round(now, rpdo=csp)
        now_wall = _time.monotonic()
        with self._lock:
            for d in self.drives:
                alive = self._alive(d, now_wall)
                if alive != d.alive:
                    d.alive = alive
                    self.events.append(DriveEvent(now, "heartbeat-back" if alive else "heartbeat-lost", d.cable,
                                                  f"{d.name}: heartbeat {'back' if alive else 'lost'}"
                                                  + ("" if alive else f" (none for {self.cfg.heartbeat_timeout_ms} ms, "
                                                                      f"or NMT state {d.hb_state})")))
            fault = self._fault_text()
            fresh = self._complete and all(d.alive for d in self.drives)
            if fresh:
                angles = self.encoder.angle_of_counts([d.pos for d in self.drives])
                tens = np.array([d.tension for d in self.drives], float)
                self._last_fb = DriveFeedback(self._t_round, angles, tens, fault)
            elif self._last_fb is not None and self._last_fb.fault != fault:
                fb = self._last_fb
                self._last_fb = DriveFeedback(fb.time, fb.drum_angles_rad, fb.tensions_n, fault)
            return self._last_fb

    def _fault_text(self) -> str:
        out = []
        for d in self.drives:
            why = []
            if d.state in (S.FAULT, S.FAULT_REACTION_ACTIVE):
                why.append(f"CiA 402 {d.state.value} (statusword 0x{d.sw:04X})")
            why += [f"EMCY 0x{e.code:04X} ({e.get_desc()})" for e in d.emcy]
            if why:
                out.append(f"{d.name}: " + ", ".join(why))
        return "; ".join(out)

    # --- operator actions -------------------------------------------------------------------------------
    def fault_reset(self) -> bool:
        """The operator's reset: fault reset (controlword bit 7) of every drive in FAULT, NMT start of a
        drive that is not OPERATIONAL (it rebooted: configured again first), the walk to OPERATION
        ENABLED, then a bus round. Returns True when every drive is enabled and answering."""
        t = self._now()
        with self._io:
            ok = True
            for d in self.drives:
                try:
                    if d.hb_state != 5:
                        d.node.nmt.send_command(0x80)
                        self._configure(d)
                        d.node.nmt.send_command(0x01)
                        self._wait_operational(d, self.cfg.start_timeout_ms / 1000)
                    if self._read_state(d) in (S.FAULT, S.FAULT_REACTION_ACTIVE):
                        self._sdo(d, 0x6040, None, CW.DISABLE_VOLTAGE)
                        self._sdo(d, 0x6040, None, CW.FAULT_RESET)  # the rising edge of bit 7
                        with self._lock:
                            d.emcy.clear()
                    ok &= self._enable(d)
                except CanopenError as err:
                    ok = False
                    self.events.append(DriveEvent(t, "fault-reset", d.cable, f"{d.name}: reset failed: {err}"))
            self._bus_round(t, rpdo=False)
            self._reference()
            self.events.append(DriveEvent(t, "fault-reset", "", "fault reset: all drives enabled" if ok
                                          else "fault reset: not all drives could be enabled"))
            return ok and self._complete

    def quick_stop(self) -> None:
        """Quick stop (controlword 0x0002) of every drive: each stops on its quick stop ramp and holds
        (QUICK STOP ACTIVE); :meth:`fault_reset` enables them again."""
        t = self._now()
        failed = []
        with self._io:
            for d in self.drives:
                try:
                    self._sdo(d, 0x6040, None, CW.QUICK_STOP)
                    self._read_state(d)
                except CanopenError as err:
                    failed.append(str(err))
        self.events.append(DriveEvent(t, "quick-stop", "", "quick stop of every drive"
                                      + (f"; not reached: {'; '.join(failed)}" if failed else "")))

    # --- information --------------------------------------------------------------------------------------
    def statuswords(self) -> dict[str, int]:
        """The last statusword of each drive (from its TPDO or an SDO read) {cable: statusword}."""
        with self._lock:
            return {d.cable: d.sw for d in self.drives}

    def positions_counts(self) -> dict[str, int]:
        """The last position actual of each drive [counts]."""
        with self._lock:
            return {d.cable: d.pos for d in self.drives}

    def walk(self, cable: str) -> list[tuple[int, int]]:
        """The last walk to OPERATION ENABLED of ``cable``'s drive: [(controlword, statusword after it)]."""
        return list(self.drives[self.cables.index(cable)].walk)

    def take_events(self) -> list[DriveEvent]:
        """The events since the last call (and forget them)."""
        with self._lock:
            ev, self.events = self.events, []
        return ev

    def traffic(self) -> dict:
        """Frames by service: {'tx': ..., 'rx': ..., 'rounds', 'refused'}."""
        return {**self.network.traffic(), "rounds": self.rounds, "refused": self.refused,
                "incomplete_rounds": self.incomplete_rounds}

    def close(self) -> None:
        """Leave the bus. The drives are left as they are (enabled, holding the last set-point);
        with ``master_node_id``, the master's heartbeat stops and each drive faults after its consumer
        time (EMCY 0x8130)."""
        if not self._closed:
            self._closed = True
            if self._hb_task is not None:
                self._hb_task.stop()  # drives consuming it fault after their consumer time
            self.network.disconnect()


class DriveResetChannel:
    """An OperatorChannel whose ``take`` acts on the drives when the request it hands to the cycle
    is a ``reset`` (the drives' fault reset: done before the state machine reads their health, so the
    reset leaves ESTOP in the same cycle when the fault is gone) or an ``estop`` (the drives' quick
    stop: they stop on their ramp and hold, where the cycle only stops sending). Front ends submit to
    it (or to the channel it wraps) as to any OperatorChannel."""

    def __init__(self, channel: OperatorChannel, drives: CiA402Drives):
        self.channel, self.drives = channel, drives
        self.last_reset_ok: bool | None = None

    def submit(self, command, *, user: str = "", source: str = "") -> OperatorRequest:
        return self.channel.submit(command, user=user, source=source)

    def take(self) -> OperatorRequest | None:
        req = self.channel.take()
        if req is not None and req.command is Command.RESET:
            self.last_reset_ok = self.drives.fault_reset()
        elif req is not None and req.command is Command.ESTOP:
            self.drives.quick_stop()
        return req

    def pending(self) -> int:
        return self.channel.pending()

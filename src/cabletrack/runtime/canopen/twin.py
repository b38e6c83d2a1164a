"""The twin's winch drives as CANopen nodes: one ``canopen.LocalNode`` per winch on a real python-can
bus, each a CiA 402 servo drive in front of the twin's ``Drives`` (``runtime.twin.TwinDrives``).

:func:`serve_twin_drives` starts them; the master (:class:`~cabletrack.runtime.canopen.master.CiA402Drives`,
or any CANopen master) finds them as it would find the plant's drives:

- NMT: each node boots (boot-up message), sits in PRE-OPERATIONAL until the master starts it, and
  produces its heartbeat (0x1017, written by the master; the bus configuration's ``heartbeat_ms``
  before that); a reset (node or communication) boots it again;
- SDO: the object dictionary of :func:`~cabletrack.runtime.canopen.od.winch_od` (``twin=True``);
  the PDO mapping the master writes (0x1400/0x1600, 0x1800/0x1A00) is read back when the node is
  started, so the master's mapping is the one used;
- CiA 402: the state machine of :mod:`~cabletrack.runtime.canopen.cia402` on the controlword (by
  SDO or RPDO); profile position (a set-point on the rising edge of bit 4, acknowledged in bit 12)
  or cyclic synchronous position (the target taken at each SYNC);
- time and motion: the TIME object gives the run's time (a twin runs faster than real time, so its
  drives move in the run's time, not the wall's); at each SYNC every enabled drive moves toward its
  set-point by at most its profile velocity (0x6081) times the time since the previous SYNC (at
  least 0.1 s: the inner tension loop re-commands at the same time, as ``TwinDrives`` allows), the
  set of all winches' positions goes to ``drives.command(t, lengths)`` and ``drives.feedback()``
  gives the positions (drum angles -> counts), the tensions (0x2100) and the velocities back; target
  reached (bit 10) within the position window (0x6067), following error (bit 13, CSP) when the step
  was cut; then each started node sends its synchronous TPDOs;
- faults: :meth:`TwinDriveServer.raise_fault` (or an SDO write of an EMCY error code to 0x2F00, a
  fault of the wrapped drives, or the master's heartbeat missing for the consumer time the master
  set in 0x1016: EMCY 0x8130) puts the drive in FAULT, sets the error register (0x1001), pushes the
  code on the pre-defined error field (0x1003) and sends EMCY; a fault reset (controlword bit 7)
  clears it and sends the EMCY "error reset"; :meth:`TwinDriveServer.silence_heartbeat` (or 0x2F01 = 1)
  stops a node's heartbeat while it goes on answering SDOs and PDOs.

Run it alone: ``python -m cabletrack.runtime.canopen.twin --plant mosaic-30m --interface serial
--channel /tmp/ttyDRV --start 2026-06-21T12:00:00Z`` (one line of JSON on stdout when the nodes are
up; SIGTERM ends it and prints the traffic counts).
"""

from __future__ import annotations

import datetime as _dt
import threading
import time as _time

import numpy as np
from canopen import LocalNode
from canopen.sdo import SdoAbortedError

from . import cia402
from .bus import connect, time_from_payload
from .cia402 import CW_HALT, CW_NEW_SETPOINT, DriveState as S
from .config import CanopenConfig
from .encoder import DrumEncoder
from .od import (FAULT_INJECT, HEARTBEAT_SILENCE, MODE_CSP, MODE_PP, RPDO_COUNT, TENSION, winch_od)

__all__ = ["serve_twin_drives", "TwinDriveServer", "main"]

MIN_STEP_S = 0.1  # a SYNC at the same run time still moves this much time's worth (TwinDrives' rule) [s]


def _error_register(code: int) -> int:
    """CiA 301 0x1001 for an EMCY code: bit 0 generic always; current, voltage, temperature, communication."""
    cls = {0x2: 1 << 1, 0x3: 1 << 2, 0x4: 1 << 3, 0x8: 1 << 4}.get(code >> 12, 0)
    return 0x01 | cls


class _Axis:
    """One winch's drive: its node, CiA 402 state and servo."""

    def __init__(self, node: LocalNode, index: int):
        self.node, self.i = node, index
        self.state = S.SWITCH_ON_DISABLED
        self.cw = 0
        self.mode = MODE_PP
        self.target = 0          # 0x607A [counts]
        self.goal = 0            # the set-point being followed [counts]
        self.pos = 0             # position actual [counts]
        self.vel = 0             # velocity actual [counts/s]
        self.tension = 0.0       # [N]
        self.cmd = 0             # the position last sent to the wrapped drives [counts]
        self.ack = False         # PP set-point acknowledge
        self.limited = False     # internal limit active
        self.following_error = False
        self.fault_code = 0
        self.errors: list[int] = []  # 0x1003, newest first
        self.silenced = False
        self.rpdos = 0
        self.consumer: tuple[int, float] | None = None  # 0x1016: (the master's node id, time [s])
        self.consumer_armed = False  # a heartbeat of the master came since the last heartbeat event
        self.hooked = False  # the RPDO callbacks are attached (once: the maps are the node's for good)

    def statusword(self, window: int) -> int:
        sw = cia402.STATUSWORD[self.state]
        if self.state is S.OPERATION_ENABLED:
            if abs(self.pos - self.goal) <= window:
                sw |= cia402.SW_TARGET_REACHED
            if self.mode == MODE_PP and self.ack:
                sw |= cia402.SW_SETPOINT_ACK
            if self.mode == MODE_CSP:
                sw |= cia402.SW_SETPOINT_ACK  # the drive follows the command value
                if self.following_error:
                    sw |= cia402.SW_FOLLOWING_ERROR
        if self.limited:
            sw |= cia402.SW_INTERNAL_LIMIT
        return sw


class TwinDriveServer:
    """The twin's drives on a bus (module docstring). Built by :func:`serve_twin_drives`.

    cables: the cable names (the drives' order); node_ids: {cable: id}; network: the CountingNetwork."""

    def __init__(self, bus_config: CanopenConfig, plant, drives, *, clock=None, initial_lengths_m=None,
                 start: _dt.datetime | None = None):
        cfg = bus_config if isinstance(bus_config, CanopenConfig) else CanopenConfig.model_validate(bus_config)
        self.cfg, self.plant, self.drives, self.clock = cfg, plant, drives, clock
        self.cables = tuple(drives.cables)
        self.node_ids = cfg.ids_for(self.cables)
        self.cpr = int(cfg.encoder_counts_per_rev)
        self.encoder = DrumEncoder(plant, self.cpr)  # the drives' positions are drum angles: lengths through the layers
        self._lock = threading.RLock()
        self.syncs = 0
        if start is None:
            start = clock.now() if clock is not None else _dt.datetime.now(_dt.timezone.utc)
        self.t_run = self.t_sync = start
        if initial_lengths_m is None:
            from cabletrack.control.nominal import home_lengths

            initial_lengths_m = home_lengths(plant)
        drives.command(start, np.asarray(initial_lengths_m, float))
        self.net = connect(cfg.bus_kwargs())
        self.axes: list[_Axis] = []
        try:
            for i, cable in enumerate(self.cables):
                nid = self.node_ids[cable]
                node = LocalNode(nid, winch_od(nid, twin=True))
                node.data_store.setdefault(0x1017, {})[0] = node.object_dictionary[0x1017].encode_raw(cfg.heartbeat_ms)
                node.data_store.setdefault(0x608F, {})[1] = node.object_dictionary[0x608F][1].encode_raw(self.cpr)
                ax = _Axis(node, i)
                node.add_read_callback(self._reader(ax))
                node.add_write_callback(self._writer(ax))
                self.net.add_node(node)
                self.axes.append(ax)
            self._measure(start, 0.0)
            for ax in self.axes:
                ax.target = ax.goal = ax.cmd = ax.pos
            self.net.subscribe(0x000, self._on_nmt)
            self.net.subscribe(0x080, self._on_sync)
            self.net.subscribe(0x100, self._on_time)
            for ax in self.axes:
                self._boot(ax)
        except Exception:
            self.net.disconnect()
            raise
        self._master_seen: dict[int, float] = {}
        self._stop = threading.Event()
        self._watch = threading.Thread(target=self._consumers, name="twin-drives-heartbeat-consumer", daemon=True)
        self._watch.start()

    # --- NMT ------------------------------------------------------------------------------------
    def _boot(self, ax: _Axis) -> None:
        """Power-on or reset: INITIALISING (boot-up message), then PRE-OPERATIONAL with the heartbeat."""
        ax.node.nmt.send_command(0x81)  # state 0: sends the boot-up message
        ax.node.nmt.send_command(0x80)  # to PRE-OPERATIONAL: starts the heartbeat (0x1017)
        if ax.silenced:
            ax.node.nmt.stop_heartbeat()

    def _on_nmt(self, can_id, data, timestamp) -> None:
        if len(data) < 2:
            return
        cmd, target = data[0], data[1]
        with self._lock:
            for ax in self.axes:
                if target not in (0, ax.node.id):
                    continue
                if cmd in (0x81, 0x82):
                    if cmd == 0x81:  # reset node: the drive's application too
                        ax.state, ax.fault_code, ax.cw = S.SWITCH_ON_DISABLED, 0, 0
                    self._boot(ax)
                elif cmd == 0x01:
                    self._start_pdos(ax)

    def _start_pdos(self, ax: _Axis) -> None:
        """Read the PDO configuration the master wrote (from the node's own dictionary)."""
        node = ax.node
        node.rpdo.read()
        node.tpdo.read()
        if not ax.hooked:
            for m in node.rpdo.map.values():
                m.add_callback(self._rpdo(ax))
            ax.hooked = True

    def _rpdo(self, ax: _Axis):
        def on(pdo_map) -> None:
            if ax.node.nmt.state != "OPERATIONAL":
                return
            with self._lock:
                ax.rpdos += 1
                # the controlword last: its set-point edge takes the target of the same PDO
                for var in sorted(pdo_map.map, key=lambda v: v.index == 0x6040):
                    if var.length:
                        ax.node.set_data(var.index, var.subindex, var.get_data())
        return on

    # --- SDO access ------------------------------------------------------------------------------
    def _reader(self, ax: _Axis):
        def read(index, subindex, od):
            with self._lock:
                if index == 0x6041:
                    return ax.statusword(self._u32(ax, 0x6067))
                if index == 0x6064:
                    return ax.pos
                if index == 0x606C:
                    return ax.vel
                if index == TENSION:
                    return float(ax.tension)
                if index == 0x6061:
                    return ax.mode
                if index == 0x6060:
                    return ax.mode
                if index == 0x6040:
                    return ax.cw
                if index == 0x607A:
                    return ax.target
                if index == 0x1001:
                    return _error_register(ax.fault_code) if ax.fault_code else 0
                if index == 0x1003:
                    return len(ax.errors) if subindex == 0 else (ax.errors[subindex - 1] if subindex <= len(ax.errors) else 0)
                if index == RPDO_COUNT:
                    return ax.rpdos
                if index == HEARTBEAT_SILENCE:
                    return int(ax.silenced)
            return None
        return read

    def _writer(self, ax: _Axis):
        def write(index, subindex, od, data):
            value = od.decode_raw(data)
            with self._lock:
                if index == 0x6040:
                    self._controlword(ax, int(value))
                elif index == 0x607A:
                    ax.target = int(value)
                elif index == 0x6060:
                    if value not in (MODE_PP, MODE_CSP):
                        raise SdoAbortedError(0x06090030)  # value range of parameter exceeded
                    ax.mode = int(value)
                elif index == 0x1003 and subindex == 0:
                    if value != 0:
                        raise SdoAbortedError(0x06090030)
                    ax.errors.clear()
                elif index == FAULT_INJECT:
                    if value:
                        self._fault(ax, int(value))
                elif index == HEARTBEAT_SILENCE:
                    self._silence(ax, bool(value))
                elif index == 0x1016 and subindex == 1:
                    nid, ms = int(value) >> 16 & 0x7F, int(value) & 0xFFFF
                    ax.consumer = (nid, ms / 1000) if nid and ms else None
                    ax.consumer_armed = False
                    if ax.consumer:
                        self.net.subscribe(0x700 + nid, self._on_master_heartbeat)
                elif index == 0x1017 and ax.silenced:
                    ax.node.nmt.stop_heartbeat()  # the NMT service (called before us) restarted it
        return write

    @staticmethod
    def _u32(ax: _Axis, index: int, sub: int = 0) -> int:
        node = ax.node
        obj = node.object_dictionary[index]
        obj = obj if sub == 0 and not hasattr(obj, "subindices") else obj[sub]
        try:
            raw = node.data_store[index][sub]
        except KeyError:
            return obj.default
        return obj.decode_raw(raw)

    # --- CiA 402 ----------------------------------------------------------------------------------
    def _controlword(self, ax: _Axis, cw: int) -> None:
        command = cia402.decode_controlword(cw, ax.cw)
        before = ax.state
        if command == "fault reset" and ax.state is S.FAULT:
            ax.fault_code = 0
            ax.node.emcy.reset(0)
        ax.state = cia402.next_state(ax.state, command)
        if ax.state is S.OPERATION_ENABLED and before is not S.OPERATION_ENABLED:
            ax.goal = ax.target = ax.pos  # enabling holds where the drum is
            ax.ack = False
        if ax.state is S.QUICK_STOP_ACTIVE:
            ax.goal = ax.pos
        if ax.state is S.OPERATION_ENABLED and ax.mode == MODE_PP:
            if cw & CW_NEW_SETPOINT and not ax.cw & CW_NEW_SETPOINT:
                ax.goal, ax.ack = self._limit(ax, ax.target), True  # change set immediately either way
            elif not cw & CW_NEW_SETPOINT:
                ax.ack = False
        ax.cw = cw

    def _limit(self, ax: _Axis, counts: int) -> int:
        lo, hi = self._u32(ax, 0x607D, 1), self._u32(ax, 0x607D, 2)
        ax.limited = not lo <= counts <= hi
        return min(max(counts, lo), hi)

    def _fault(self, ax: _Axis, code: int) -> None:
        ax.state, ax.fault_code = S.FAULT, code
        ax.errors.insert(0, code)
        del ax.errors[8:]
        ax.node.emcy.send(code, _error_register(code), b"\x00" * 5)

    def _silence(self, ax: _Axis, silent: bool) -> None:
        ax.silenced = silent
        if silent:
            ax.node.nmt.stop_heartbeat()
        else:
            ax.node.nmt.start_heartbeat(self._u32(ax, 0x1017))

    # --- the heartbeat consumer (0x1016): the master's heartbeat ----------------------------------------
    def _on_master_heartbeat(self, can_id, data, timestamp) -> None:
        nid = can_id - 0x700
        with self._lock:
            self._master_seen[nid] = _time.monotonic()
            for ax in self.axes:
                if ax.consumer and ax.consumer[0] == nid:
                    ax.consumer_armed = True  # monitoring starts with the first heartbeat (CiA 301 7.2.8.3.2.2)

    def _consumers(self) -> None:
        while not self._stop.wait(0.02):
            with self._lock:
                now = _time.monotonic()
                for ax in self.axes:
                    if not (ax.consumer and ax.consumer_armed):
                        continue
                    nid, limit = ax.consumer
                    if now - self._master_seen.get(nid, now) > limit:
                        ax.consumer_armed = False
                        if ax.state is not S.FAULT:
                            self._fault(ax, 0x8130)  # heartbeat error

    # --- time, SYNC and motion ------------------------------------------------------------------------
    def _on_time(self, can_id, data, timestamp) -> None:
        if len(data) >= 6:
            t = time_from_payload(data)
            with self._lock:
                self.t_run = t  # a master that starts over (an earlier time) is followed too
                if self.clock is not None and hasattr(self.clock, "advance_to"):
                    self.clock.advance_to(t)

    def _on_sync(self, can_id, data, timestamp) -> None:
        with self._lock:
            t = self.t_run
            dt = max((t - self.t_sync).total_seconds(), 0.0)  # 0 when the run's time went back
            self.t_sync, self.syncs = t, self.syncs + 1
            moved = False
            for ax in self.axes:
                if ax.node.nmt.state != "OPERATIONAL" or ax.state is not S.OPERATION_ENABLED:
                    continue
                want = ax.goal
                if ax.mode == MODE_CSP:
                    want = ax.goal = self._limit(ax, ax.target)
                elif ax.cw & CW_HALT:
                    want = ax.pos
                v = self._u32(ax, 0x6081) or self.plant.winch.max_speed_m_s * self.encoder.counts_per_m_outer
                cap = int(v * max(dt, MIN_STEP_S))
                # the profile generator's demand position goes on from its own last value, as a drive's
                # does: the wrapped servo follows it with its lag (stepping from the measured position
                # instead would rate-limit twice, and a lagging servo would creep)
                base = ax.cmd if ax.cw & CW_HALT == 0 else ax.pos
                step = int(np.clip(want - base, -cap, cap))
                ax.following_error = abs(ax.cmd - ax.pos) > cap
                if base + step != ax.cmd:
                    ax.cmd, moved = base + step, True
            if moved:
                self.drives.command(t, self.encoder.length_of_counts([ax.cmd for ax in self.axes]))
            self._measure(t, dt)
            for ax in self.axes:
                if ax.node.nmt.state != "OPERATIONAL":
                    continue
                for m in ax.node.tpdo.map.values():
                    if m.enabled and m.trans_type is not None and 1 <= m.trans_type <= 240 \
                            and self.syncs % m.trans_type == 0:
                        for var in m.map:
                            if var.length:
                                var.set_data(ax.node.get_data(var.index, var.subindex))
                        m.transmit()

    def _measure(self, t, dt: float) -> None:
        """Positions, velocities and tensions from the wrapped drives' feedback; their fault is a
        drive fault (EMCY 0xFF00, device specific)."""
        fb = self.drives.feedback()
        if fb is None:
            return
        for k, ax in enumerate(self.axes):
            pos = int(round(float(self.encoder.counts_of_angle(fb.drum_angles_rad[k]))))
            if dt > 0:
                ax.vel = int(round((pos - ax.pos) / dt))
            ax.pos = pos
            if fb.tensions_n is not None:
                ax.tension = float(fb.tensions_n[k])
            if fb.fault and ax.state is not S.FAULT and not ax.fault_code:
                self._fault(ax, 0xFF00)

    # --- the server's own API -------------------------------------------------------------------------
    def _axis(self, cable: str) -> _Axis:
        if cable not in self.cables:
            raise ValueError(f"no drive for cable {cable!r}; the drives are {list(self.cables)}")
        return self.axes[self.cables.index(cable)]

    def raise_fault(self, cable: str, code: int = 0x2310) -> None:
        """Put ``cable``'s drive in FAULT with EMCY error ``code`` (default 0x2310: continuous over-current)."""
        if not 0 < code <= 0xFFFF:
            raise ValueError(f"an EMCY error code is 0x0001..0xFFFF, got {code!r}")
        with self._lock:
            self._fault(self._axis(cable), code)

    def silence_heartbeat(self, cable: str, silent: bool = True) -> None:
        """Stop (``silent``) or restore ``cable``'s node heartbeat; it still answers SDOs and PDOs."""
        with self._lock:
            self._silence(self._axis(cable), silent)

    def state(self, cable: str) -> str:
        """The CiA 402 state of ``cable``'s drive (its name)."""
        return self._axis(cable).state.value

    def traffic(self) -> dict:
        """Frames sent and received by the twin's nodes, by service ({'tx': ..., 'rx': ...}; the
        heartbeats, sent by python-can's periodic tasks, are not in 'tx')."""
        return self.net.traffic()

    def close(self) -> None:
        """Stop the heartbeats and leave the bus."""
        self._stop.set()
        self._watch.join(timeout=1)
        for ax in self.axes:
            ax.node.nmt.stop_heartbeat()
        self.net.disconnect()


def serve_twin_drives(bus_config, plant, drives, *, clock=None, initial_lengths_m=None) -> TwinDriveServer:
    """Serve ``drives`` (the twin's ``Drives``, e.g. ``TwinDrives``) as one CiA 402 node per winch on
    the bus of ``bus_config`` (a :class:`CanopenConfig` or its dict: interface, channel, bitrate,
    node ids, encoder counts per revolution, heartbeat time). plant: the nominal Plant (drum radius,
    winch speed); clock: the clock ``drives`` stamps its feedback with: a clock with ``advance_to``
    (``SourceClock``) follows the TIME object, the run's time; initial_lengths_m: (n_cables,) [m] where
    the drums stand at power-on (default the nominal lengths at the stow pose). Returns the running
    :class:`TwinDriveServer` (``close()`` to stop it); the nodes answer from its return on."""
    return TwinDriveServer(bus_config, plant, drives, clock=clock, initial_lengths_m=initial_lengths_m)


def main(argv=None) -> int:
    """``python -m cabletrack.runtime.canopen.twin``: the twin's drives of a plant on a bus, until SIGTERM."""
    import argparse
    import json
    import signal
    import sys

    from cabletrack.plant import load_plant
    from cabletrack.runtime.backends import SourceClock, parse_utc
    from cabletrack.runtime.twin import TwinDrives, TwinWorld

    p = argparse.ArgumentParser(prog="python -m cabletrack.runtime.canopen.twin", description=main.__doc__)
    p.add_argument("--plant", required=True)
    p.add_argument("--interface", required=True)
    p.add_argument("--channel", required=True)
    p.add_argument("--bitrate", type=int, default=500_000)
    p.add_argument("--start", required=True, help="the run's start, ISO-8601 with its offset")
    p.add_argument("--hours", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--heartbeat-ms", type=int, default=100)
    p.add_argument("--counts-per-rev", type=int, default=1 << 20)
    a = p.parse_args(argv)
    try:
        plant = load_plant(a.plant)
        start = parse_utc(a.start, "--start")
        cfg = CanopenConfig(interface=a.interface, channel=a.channel, bitrate=a.bitrate, heartbeat_ms=a.heartbeat_ms,
                            encoder_counts_per_rev=a.counts_per_rev)
        world = TwinWorld(plant, start, start + _dt.timedelta(hours=a.hours), plant.controller.step_s, seed=a.seed)
        clock = SourceClock(start)
        server = serve_twin_drives(cfg, plant, TwinDrives(world, clock, ideal=True), clock=clock)  # the nodes are the servos
    except Exception as err:  # noqa: BLE001 - a program's last word: the reason, no traceback
        print(f"error: {err}", file=sys.stderr)
        return 2
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    print(json.dumps({"ready": True, "node_ids": server.node_ids}), flush=True)
    done.wait()
    server.close()
    print(json.dumps({"traffic": server.traffic(), "syncs": server.syncs}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

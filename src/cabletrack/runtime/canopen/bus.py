"""The bus: a canopen Network over python-can that counts every frame by CANopen service, and the
TIME object's encoding (CiA 301 section 7.2.6: the run's clock to the drives).

Counting: frames sent through :meth:`CountingNetwork.send_message` (SDO, PDO, NMT, SYNC, TIME,
EMCY) and frames received (a python-can listener) are counted per service; periodic frames that
python-can sends by itself (a node's heartbeat) are counted by the receiving side only.
"""

from __future__ import annotations

import datetime as _dt
import struct
import threading
from collections import Counter

import can
import canopen

__all__ = ["CountingNetwork", "service_of", "frame_bits", "time_payload", "time_from_payload", "connect"]

_EPOCH_1984 = _dt.datetime(1984, 1, 1, tzinfo=_dt.timezone.utc)
_TIME = struct.Struct("<LH")


def service_of(cob_id: int) -> str:
    """The CANopen service of a COB-ID (the pre-defined connection set): nmt, sync, emcy, time,
    tpdo1..4, rpdo1..4, sdo_tx (server to client), sdo_rx, heartbeat; 'other' outside it."""
    if cob_id == 0x000:
        return "nmt"
    if cob_id == 0x080:
        return "sync"
    if cob_id == 0x100:
        return "time"
    f = cob_id & 0x780
    if f == 0x080:
        return "emcy"
    table = {0x180: "tpdo1", 0x200: "rpdo1", 0x280: "tpdo2", 0x300: "rpdo2", 0x380: "tpdo3", 0x400: "rpdo3",
             0x480: "tpdo4", 0x500: "rpdo4", 0x580: "sdo_tx", 0x600: "sdo_rx", 0x700: "heartbeat"}
    return table.get(f, "other")


def frame_bits(dlc: int) -> int:
    """Bits on the wire of a CAN 2.0A data frame with ``dlc`` data bytes, worst-case bit stuffing
    (Davis, Burns, Bril, Lukkien: "Controller Area Network (CAN) schedulability analysis: refuted,
    revisited and revised", Real-Time Systems 35 (2007), doi:10.1007/s11241-007-9012-7, section 3:
    g + 8 n + 13 + floor((g + 8 n - 1) / 4) with g = 34; 135 bits for 8 bytes)."""
    return 34 + 8 * dlc + 13 + (34 + 8 * dlc - 1) // 4


def time_payload(t: _dt.datetime) -> bytes:
    """The TIME object's 6 bytes for ``t`` (timezone-aware): milliseconds after midnight (28 bits)
    and days since 1984-01-01."""
    ms = round((t - _EPOCH_1984).total_seconds() * 1000)
    days, ms = divmod(ms, 86_400_000)
    return _TIME.pack(ms, days)


def time_from_payload(data: bytes) -> _dt.datetime:
    """The time a TIME object's payload carries (UTC, ms resolution)."""
    ms, days = _TIME.unpack(bytes(data[:6]))
    return _EPOCH_1984 + _dt.timedelta(days=days, milliseconds=ms & 0x0FFFFFFF)


class _Counter(can.Listener):
    def __init__(self, net: "CountingNetwork"):
        self.net = net

    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_error_frame:
            with self.net._count_lock:
                self.net.rx[service_of(msg.arbitration_id)] += 1
                self.net.bits += frame_bits(msg.dlc)


class CountingNetwork(canopen.Network):
    """A canopen Network that counts frames: ``tx`` and ``rx`` are Counters by service."""

    NOTIFIER_CYCLE = 0.1  # the receive thread's longest wait: closing the bus takes at most this [s]

    def __init__(self, bus=None):
        super().__init__(bus)
        self.tx: Counter = Counter()
        self.rx: Counter = Counter()
        self.bits = 0  # on the wire, both directions, worst-case stuffing
        self._count_lock = threading.Lock()
        self.listeners.append(_Counter(self))

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        with self._count_lock:
            self.tx[service_of(can_id)] += 1
            self.bits += frame_bits(len(data))

    def traffic(self) -> dict:
        """{'tx': {service: frames}, 'rx': {...}, 'bits': on the wire (worst-case stuffing)} so far."""
        with self._count_lock:
            return {"tx": dict(self.tx), "rx": dict(self.rx), "bits": self.bits}


def connect(bus_kwargs: dict) -> CountingNetwork:
    """A CountingNetwork connected to ``can.Bus(**bus_kwargs)``; a bus that cannot be opened raises
    ValueError naming the interface, the channel and python-can's reason."""
    kw = dict(bus_kwargs)
    if kw.get("interface") in ("serial", "udp_multicast", "virtual"):
        kw.pop("bitrate", None)  # these take no bit rate (udp_multicast refuses one)
    net = CountingNetwork()
    try:
        net.connect(**kw)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as err:
        raise ValueError(f"CANopen bus {kw.get('interface')!r} channel {kw.get('channel')!r}: cannot open it: "
                         f"{err}") from None
    return net

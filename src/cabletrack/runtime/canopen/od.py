"""The object dictionary of a winch drive (CiA 301 communication objects, CiA 402 drive profile),
built in code: one function, used by the master (``RemoteNode``) and by the twin's nodes
(``LocalNode``), so both sides agree on every index, type and default.

====== === ====================================== ======= ====  =====================================
index  sub name                                   type    acc   note
====== === ====================================== ======= ====  =====================================
0x1000     device type                            U32     ro    0x00020192: CiA 402, servo drive
0x1001     error register                         U8      ro    bit 0 generic, bit 1 current, ...
0x1003 0-8 pre-defined error field                U32     ro    sub 0 count (write 0 clears), 1 newest
0x1014     COB-ID EMCY                            U32     ro    0x80 + node id
0x1017     producer heartbeat time                U16     rw    [ms]; written by the master at start-up
0x1018 1-4 identity (vendor, product, rev, serial) U32     ro
0x1400 1-2 RPDO1 communication (COB-ID, type)      U32/U8  rw    0x200 + id
0x1600 0-8 RPDO1 mapping                          U32     rw    controlword, target position
0x1800 1-6 TPDO1..4 communication (0x1800-0x1803)  U32/U8  rw    0x180/0x280/0x380/0x480 + id
0x1A00 0-8 TPDO1..4 mapping (0x1A00-0x1A03)        U32     rw    see PDO_MAPPING
0x2100     cable tension (load cell)              REAL32  ro    [N]
0x6040     controlword                            U16     rw
0x6041     statusword                             U16     ro
0x6060     modes of operation                     I8      rw    1 profile position, 8 cyclic sync pos.
0x6061     modes of operation display             I8      ro
0x6064     position actual value                  I32     ro    [counts]
0x6067     position window                        U32     rw    [counts]: target reached within it
0x606C     velocity actual value                  I32     ro    [counts/s]
0x607A     target position                        I32     rw    [counts]
0x607D 1-2 software position limit (min, max)     I32     rw    [counts]
0x6081     profile velocity                       U32     rw    [counts/s]
0x6083     profile acceleration                   U32     rw    [counts/s^2]
0x6084     profile deceleration                   U32     rw    [counts/s^2]
0x6085     quick stop deceleration                U32     rw    [counts/s^2]
0x608F 1-2 position encoder resolution            U32     ro    increments per motor revolutions
0x6502     supported drive modes                  U32     ro    bit 0 PP, bit 7 CSP
====== === ====================================== ======= ====  =====================================

The twin's nodes add three objects of their own (``twin=True``), reached by SDO from a test or a
supervisor, never mapped: 0x2F00 (U16, wo) raise a drive fault with this EMCY error code; 0x2F01
(U8, rw) 1 silences the node's heartbeat, 0 restores it; 0x2F02 (U32, ro) RPDOs the node received.

Reference: CiA 301 v4.2.0, CANopen application layer and communication profile (2011); CiA 402-2
v4.1, drives and motion control device profile, part 2: operation modes and application data (2016).
"""

from __future__ import annotations

from canopen import objectdictionary as odm
from canopen.objectdictionary import ODArray, ODRecord, ODVariable, ObjectDictionary

__all__ = ["winch_od", "PDO_MAPPING", "DEVICE_TYPE", "MODE_PP", "MODE_CSP", "TENSION", "FAULT_INJECT",
           "HEARTBEAT_SILENCE", "RPDO_COUNT"]

DEVICE_TYPE = 0x00020192  # CiA 402 (0x192), additional information: servo drive (0x02)
MODE_PP, MODE_CSP = 1, 8
TENSION = 0x2100
FAULT_INJECT, HEARTBEAT_SILENCE, RPDO_COUNT = 0x2F00, 0x2F01, 0x2F02

# what the master maps at start-up (by SDO) and the twin's nodes have as default:
# (kind, number, COB-ID base, [(index, subindex, bits), ...]); TPDOs are sent on every SYNC
PDO_MAPPING = (
    ("rpdo", 1, 0x200, [(0x6040, 0, 16), (0x607A, 0, 32)]),   # controlword + target position
    ("tpdo", 1, 0x180, [(0x6041, 0, 16), (0x6064, 0, 32)]),   # statusword + position actual
    ("tpdo", 2, 0x280, [(TENSION, 0, 32), (0x606C, 0, 32)]),  # tension + velocity actual
)
PDO_NOT_VALID = 1 << 31


def _var(name, index, sub, dtype, access="rw", default=None) -> ODVariable:
    v = ODVariable(name, index, sub)
    v.data_type, v.access_type, v.default = dtype, access, default
    return v


def _record(od: ObjectDictionary, name: str, index: int, members) -> None:
    r = ODRecord(name, index)
    for sub, (n, dtype, access, default) in enumerate(members):
        if n is not None:
            r.add_member(_var(n, index, sub, dtype, access, default))
    od.add_object(r)


def winch_od(node_id: int, *, twin: bool = False) -> ObjectDictionary:
    """The object dictionary of winch drive ``node_id`` (1..127) (module docstring); ``twin`` adds the
    twin's fault-injection objects."""
    if not (isinstance(node_id, int) and 1 <= node_id <= 127):
        raise ValueError(f"a CANopen node id is an integer in 1..127, got {node_id!r}")
    U8, U16, U32, I8, I32, R32 = (odm.UNSIGNED8, odm.UNSIGNED16, odm.UNSIGNED32, odm.INTEGER8, odm.INTEGER32,
                                  odm.REAL32)
    od = ObjectDictionary()
    od.node_id = node_id
    od.add_object(_var("Device type", 0x1000, 0, U32, "ro", DEVICE_TYPE))
    od.add_object(_var("Error register", 0x1001, 0, U8, "ro", 0))
    errs = ODArray("Pre-defined error field", 0x1003)
    errs.add_member(_var("Number of errors", 0x1003, 0, U8, "rw", 0))
    for s in range(1, 9):
        errs.add_member(_var(f"Standard error field {s}", 0x1003, s, U32, "ro", 0))
    od.add_object(errs)
    od.add_object(_var("COB-ID EMCY", 0x1014, 0, U32, "ro", 0x80 + node_id))
    od.add_object(_var("Producer heartbeat time", 0x1017, 0, U16, "rw", 0))
    _record(od, "Identity", 0x1018, [("Number of entries", U8, "ro", 4), ("Vendor-ID", U32, "ro", 0),
                                     ("Product code", U32, "ro", 0x402), ("Revision number", U32, "ro", 1),
                                     ("Serial number", U32, "ro", node_id)])
    defaults = {(k, n): (base, entries) for k, n, base, entries in PDO_MAPPING}
    for kind, com0, map0, base0 in (("rpdo", 0x1400, 0x1600, 0x200), ("tpdo", 0x1800, 0x1A00, 0x180)):
        for n in range(1, 5):
            base, entries = defaults.get((kind, n), (base0 + 0x100 * (n - 1), []))
            cob = (base + node_id) | (0 if entries else PDO_NOT_VALID)
            what = "RPDO" if kind == "rpdo" else "TPDO"
            com = [("Highest sub-index", U8, "ro", 6 if kind == "tpdo" else 2), ("COB-ID", U32, "rw", cob),
                   ("Transmission type", U8, "rw", 255 if kind == "rpdo" else 1)]
            if kind == "tpdo":
                com += [("Inhibit time", U16, "rw", 0), (None, None, None, None), ("Event timer", U16, "rw", 0),
                        ("SYNC start value", U8, "rw", 0)]
            _record(od, f"{what}{n} communication parameter", com0 + n - 1, com)
            mp = [("Number of mapped objects", U8, "rw", len(entries))]
            mp += [(f"Mapped object {s}", U32, "rw", (entries[s - 1][0] << 16 | entries[s - 1][1] << 8 | entries[s - 1][2])
                    if s <= len(entries) else 0) for s in range(1, 9)]
            _record(od, f"{what}{n} mapping parameter", map0 + n - 1, mp)
    od.add_object(_var("Tension", TENSION, 0, R32, "ro", 0.0))
    od.add_object(_var("Controlword", 0x6040, 0, U16, "rw", 0))
    od.add_object(_var("Statusword", 0x6041, 0, U16, "ro", 0))
    od.add_object(_var("Modes of operation", 0x6060, 0, I8, "rw", MODE_PP))
    od.add_object(_var("Modes of operation display", 0x6061, 0, I8, "ro", MODE_PP))
    od.add_object(_var("Position actual value", 0x6064, 0, I32, "ro", 0))
    od.add_object(_var("Position window", 0x6067, 0, U32, "rw", 4))
    od.add_object(_var("Velocity actual value", 0x606C, 0, I32, "ro", 0))
    od.add_object(_var("Target position", 0x607A, 0, I32, "rw", 0))
    _record(od, "Software position limit", 0x607D, [("Highest sub-index", U8, "ro", 2),
                                                    ("Min position limit", I32, "rw", -(2**31)),
                                                    ("Max position limit", I32, "rw", 2**31 - 1)])
    od.add_object(_var("Profile velocity", 0x6081, 0, U32, "rw", 0))
    od.add_object(_var("Profile acceleration", 0x6083, 0, U32, "rw", 0))
    od.add_object(_var("Profile deceleration", 0x6084, 0, U32, "rw", 0))
    od.add_object(_var("Quick stop deceleration", 0x6085, 0, U32, "rw", 0))
    _record(od, "Position encoder resolution", 0x608F, [("Highest sub-index", U8, "ro", 2),
                                                        ("Encoder increments", U32, "ro", 1 << 20),
                                                        ("Motor revolutions", U32, "ro", 1)])
    od.add_object(_var("Supported drive modes", 0x6502, 0, U32, "ro", (1 << 0) | (1 << 7)))
    if twin:
        od.add_object(_var("Twin: raise fault (EMCY code)", FAULT_INJECT, 0, U16, "rw", 0))
        od.add_object(_var("Twin: heartbeat silenced", HEARTBEAT_SILENCE, 0, U8, "rw", 0))
        od.add_object(_var("Twin: RPDOs received", RPDO_COUNT, 0, U32, "ro", 0))
    return od

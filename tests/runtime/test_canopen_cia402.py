"""The CANopen backend's pure parts: the CiA 402 state machine against the standard's tables, the
drives' object dictionary, the TIME object's encoding, the COB-ID services, and the ``[canopen]``
section of run.toml (bad input named, before anything starts)."""

from __future__ import annotations

import datetime as dt

import pytest
from canopen import objectdictionary as odm

from cabletrack.runtime.canopen import CanopenConfig
from cabletrack.runtime.canopen.bus import frame_bits, service_of, time_from_payload, time_payload
from cabletrack.runtime.canopen.cia402 import (CW, STATUSWORD, DriveState as S, decode_controlword, next_state,
                                              path_to_enabled, state_from_statusword)
from cabletrack.runtime.canopen.od import PDO_MAPPING, winch_od
from cabletrack.runtime.config import RunConfigError, resolve, run_config_from_dict


def test_statuswords_decode_as_cia402_table_30():
    # CiA 402-2 table 30, the patterns with the don't-care bits set and cleared
    cases = {0x0000: S.NOT_READY_TO_SWITCH_ON, 0x0040: S.SWITCH_ON_DISABLED, 0x0021: S.READY_TO_SWITCH_ON,
             0x0023: S.SWITCHED_ON, 0x0027: S.OPERATION_ENABLED, 0x0007: S.QUICK_STOP_ACTIVE,
             0x000F: S.FAULT_REACTION_ACTIVE, 0x0008: S.FAULT}
    for sw, state in cases.items():
        assert state_from_statusword(sw) is state
        assert state_from_statusword(sw | 0xFF90) is state  # bits 4 and 7-15 are not part of the state
    assert {state_from_statusword(sw) for s, sw in STATUSWORD.items() if state_from_statusword(sw) is s} == set(S)


def test_controlword_commands_and_transitions():
    # CiA 402-2 table 31 and figure 14
    assert [decode_controlword(c) for c in (0x06, 0x07, 0x0F, 0x00, 0x02)] == [
        "shutdown", "switch on", "enable operation", "disable voltage", "quick stop"]
    assert decode_controlword(0x80, previous=0x0F) == "fault reset"
    assert decode_controlword(0x80, previous=0x80) == "disable voltage"  # no rising edge: bit 1 is 0
    walk = [(S.SWITCH_ON_DISABLED, CW.SHUTDOWN, S.READY_TO_SWITCH_ON),       # 2
            (S.READY_TO_SWITCH_ON, CW.SWITCH_ON, S.SWITCHED_ON),             # 3
            (S.SWITCHED_ON, CW.ENABLE_OPERATION, S.OPERATION_ENABLED),       # 4
            (S.OPERATION_ENABLED, CW.DISABLE_OPERATION, S.SWITCHED_ON),      # 5
            (S.SWITCHED_ON, CW.SHUTDOWN, S.READY_TO_SWITCH_ON),              # 6
            (S.READY_TO_SWITCH_ON, CW.QUICK_STOP, S.SWITCH_ON_DISABLED),     # 7
            (S.OPERATION_ENABLED, CW.SHUTDOWN, S.READY_TO_SWITCH_ON),        # 8
            (S.OPERATION_ENABLED, CW.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED), # 9
            (S.OPERATION_ENABLED, CW.QUICK_STOP, S.QUICK_STOP_ACTIVE),       # 11
            (S.QUICK_STOP_ACTIVE, CW.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED), # 12
            (S.FAULT, CW.FAULT_RESET, S.SWITCH_ON_DISABLED),                 # 15
            (S.QUICK_STOP_ACTIVE, CW.ENABLE_OPERATION, S.OPERATION_ENABLED), # 16
            (S.FAULT, CW.ENABLE_OPERATION, S.FAULT)]                         # a fault needs its reset
    for before, cw, after in walk:
        assert next_state(before, decode_controlword(cw)) is after, (before, hex(cw))
    for state in set(S) - {S.FAULT, S.FAULT_REACTION_ACTIVE}:
        s = state if state is not S.NOT_READY_TO_SWITCH_ON else S.SWITCH_ON_DISABLED  # it leaves by itself
        for cw in path_to_enabled(s):
            s = next_state(s, decode_controlword(cw))
        assert s is S.OPERATION_ENABLED, state


def test_the_object_dictionary_has_the_drive_profile():
    od = winch_od(5)
    want = {0x1000: (odm.UNSIGNED32, "ro"), 0x1001: (odm.UNSIGNED8, "ro"), 0x1017: (odm.UNSIGNED16, "rw"),
            0x6040: (odm.UNSIGNED16, "rw"), 0x6041: (odm.UNSIGNED16, "ro"), 0x6060: (odm.INTEGER8, "rw"),
            0x6061: (odm.INTEGER8, "ro"), 0x6064: (odm.INTEGER32, "ro"), 0x606C: (odm.INTEGER32, "ro"),
            0x607A: (odm.INTEGER32, "rw"), 0x6081: (odm.UNSIGNED32, "rw"), 0x6083: (odm.UNSIGNED32, "rw"),
            0x6084: (odm.UNSIGNED32, "rw"), 0x2100: (odm.REAL32, "ro")}
    for index, (dtype, access) in want.items():
        assert od[index].data_type == dtype and od[index].access_type == access, hex(index)
    assert od[0x1000].default == 0x00020192 and od[0x1014].default == 0x85
    assert od[0x607D][1].data_type == od[0x607D][2].data_type == odm.INTEGER32
    assert len(od[0x1003]) == 9  # count + 8 error fields
    for kind, n, base, entries in PDO_MAPPING:
        assert sum(bits for *_, bits in entries) <= 64  # one CAN frame
        com = od[(0x1400 if kind == "rpdo" else 0x1800) + n - 1]
        assert com[1].default == base + 5
        assert [od[(0x1600 if kind == "rpdo" else 0x1A00) + n - 1][s].default for s in range(1, len(entries) + 1)] == \
            [i << 16 | s << 8 | b for i, s, b in entries]
    assert 0x2F00 not in od and 0x2F00 in winch_od(5, twin=True)
    with pytest.raises(ValueError, match="1..127"):
        winch_od(128)


def test_time_object_and_services():
    t = dt.datetime(2026, 6, 21, 12, 34, 56, 789000, tzinfo=dt.timezone.utc)
    data = time_payload(t)
    days = (dt.date(2026, 6, 21) - dt.date(1984, 1, 1)).days  # CiA 301: days since 1984-01-01
    assert int.from_bytes(data[4:6], "little") == days == 15512
    assert int.from_bytes(data[:4], "little") == ((12 * 60 + 34) * 60 + 56) * 1000 + 789
    assert time_from_payload(data) == t
    assert [service_of(c) for c in (0x000, 0x080, 0x085, 0x100, 0x185, 0x205, 0x285, 0x585, 0x605, 0x705)] == [
        "nmt", "sync", "emcy", "time", "tpdo1", "rpdo1", "tpdo2", "sdo_tx", "sdo_rx", "heartbeat"]
    assert frame_bits(8) == 135 and frame_bits(0) == 55  # the worst-case lengths (Davis et al. 2007)


def run(**kw):
    data = {"plant": "mosaic-30m", "start_utc": "2026-06-21T12:00:00Z", "backend": {"drives": "canopen"}}
    data.update(kw)
    return run_config_from_dict(data)


def test_the_canopen_section_of_run_toml():
    cfg = run(canopen={"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 1_000_000})
    assert cfg.backend.drives == "canopen" and cfg.canopen.bus_kwargs()["channel"] == "PCAN_USBBUS1"
    cables = [c.name for c in resolve(cfg)[1].cables]
    assert cfg.canopen.ids_for(cables) == {c: k + 1 for k, c in enumerate(cables)}
    with pytest.raises(RunConfigError, match=r"canopen.bitrat = 5: unknown key"):
        run(canopen={"bitrat": 5})
    with pytest.raises(RunConfigError, match=r"canopen.node_ids: node ids are 1..127, got \{.ne-upper.: 0\}"):
        run(canopen={"node_ids": {"ne-upper": 0}})
    with pytest.raises(RunConfigError, match=r"canopen.mode = 'velocity'"):
        run(canopen={"mode": "velocity"})
    with pytest.raises(RunConfigError, match=r"only twin and replay backends run faster .*'canopen'"):
        run(speed=60)
    assert run(speed=60, canopen={"twin": True}).speed == 60  # the twin's drives move in the run's time
    with pytest.raises(RunConfigError, match=r"unknown cable\(s\) \['nope'\].*no node id for"):
        resolve(run(canopen={"node_ids": {"nope": 1}}))
    with pytest.raises(ValueError, match="node ids must be unique"):
        CanopenConfig(node_ids={"a": 1, "b": 1})

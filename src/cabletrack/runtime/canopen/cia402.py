"""The CiA 402 power drive state machine, as pure logic: the statusword's states, the controlword's
commands, the node's transitions (used by the twin's drives) and the master's path to a state.

States and their statusword patterns (CiA 402-2 v4.1, section 6.2, table 30; ``sw & mask == value``):

=========================  ======  ======  =====================================================
state                      mask    value   the twin's statusword (+ voltage enabled, remote)
=========================  ======  ======  =====================================================
NOT_READY_TO_SWITCH_ON     0x004F  0x0000  0x0200
SWITCH_ON_DISABLED         0x004F  0x0040  0x0250
READY_TO_SWITCH_ON         0x006F  0x0021  0x0231
SWITCHED_ON                0x006F  0x0023  0x0233
OPERATION_ENABLED          0x006F  0x0027  0x0237 (+0x0400 target reached, +0x1000 set-point ack)
QUICK_STOP_ACTIVE          0x006F  0x0007  0x0217
FAULT_REACTION_ACTIVE      0x004F  0x000F  0x021F
FAULT                      0x004F  0x0008  0x0218
=========================  ======  ======  =====================================================

Controlword commands (table 31; bit 7 fault reset acts on its rising edge): shutdown 0x0006,
switch on 0x0007, enable operation 0x000F, disable voltage 0x0000, quick stop 0x0002, disable
operation 0x0007, fault reset 0x0080. In profile position mode bit 4 is "new set-point" (rising
edge), bit 5 "change set immediately", bit 6 relative, bit 8 halt; the statusword's bit 10 is
"target reached", bit 12 "set-point acknowledge" (PP) or "drive follows the command value" (CSP),
bit 13 "following error" (CSP), bit 11 "internal limit active".
"""

from __future__ import annotations

from enum import Enum

__all__ = ["DriveState", "state_from_statusword", "STATUSWORD", "CW", "decode_controlword", "next_state",
           "path_to_enabled", "SW_TARGET_REACHED", "SW_SETPOINT_ACK", "SW_FOLLOWING_ERROR", "SW_INTERNAL_LIMIT",
           "SW_FAULT", "CW_NEW_SETPOINT", "CW_CHANGE_IMMEDIATELY", "CW_HALT", "CW_FAULT_RESET"]


class DriveState(str, Enum):
    NOT_READY_TO_SWITCH_ON = "NOT_READY_TO_SWITCH_ON"
    SWITCH_ON_DISABLED = "SWITCH_ON_DISABLED"
    READY_TO_SWITCH_ON = "READY_TO_SWITCH_ON"
    SWITCHED_ON = "SWITCHED_ON"
    OPERATION_ENABLED = "OPERATION_ENABLED"
    QUICK_STOP_ACTIVE = "QUICK_STOP_ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT_REACTION_ACTIVE"
    FAULT = "FAULT"


S = DriveState
_PATTERNS = ((0x004F, 0x0000, S.NOT_READY_TO_SWITCH_ON), (0x004F, 0x0040, S.SWITCH_ON_DISABLED),
             (0x006F, 0x0021, S.READY_TO_SWITCH_ON), (0x006F, 0x0023, S.SWITCHED_ON),
             (0x006F, 0x0027, S.OPERATION_ENABLED), (0x006F, 0x0007, S.QUICK_STOP_ACTIVE),
             (0x004F, 0x000F, S.FAULT_REACTION_ACTIVE), (0x004F, 0x0008, S.FAULT))
# the twin's statusword per state: the pattern, voltage enabled (bit 4) where the power stage may be
# on, remote (bit 9: the drive follows the controlword from the bus)
STATUSWORD = {S.NOT_READY_TO_SWITCH_ON: 0x0200, S.SWITCH_ON_DISABLED: 0x0250, S.READY_TO_SWITCH_ON: 0x0231,
              S.SWITCHED_ON: 0x0233, S.OPERATION_ENABLED: 0x0237, S.QUICK_STOP_ACTIVE: 0x0217,
              S.FAULT_REACTION_ACTIVE: 0x021F, S.FAULT: 0x0218}

SW_FAULT, SW_TARGET_REACHED, SW_INTERNAL_LIMIT = 1 << 3, 1 << 10, 1 << 11
SW_SETPOINT_ACK, SW_FOLLOWING_ERROR = 1 << 12, 1 << 13
CW_NEW_SETPOINT, CW_CHANGE_IMMEDIATELY, CW_HALT, CW_FAULT_RESET = 1 << 4, 1 << 5, 1 << 8, 1 << 7


class CW:
    """Controlword commands (the low bits; OR the mode-specific bits in)."""

    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007
    ENABLE_OPERATION = 0x000F
    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    DISABLE_OPERATION = 0x0007
    FAULT_RESET = 0x0080


def state_from_statusword(sw: int) -> DriveState | None:
    """The CiA 402 state a statusword reports (None: no state's pattern matches)."""
    for mask, value, state in _PATTERNS:
        if sw & mask == value:
            return state
    return None


def decode_controlword(cw: int, previous: int = 0) -> str:
    """The command a controlword gives: 'fault reset' (bit 7 rising from ``previous``), 'disable
    voltage', 'quick stop', 'shutdown', 'switch on' (also disable operation), 'enable operation'."""
    if cw & CW_FAULT_RESET and not previous & CW_FAULT_RESET:
        return "fault reset"
    if not cw & 0x2:
        return "disable voltage"
    if not cw & 0x4:
        return "quick stop"
    if not cw & 0x1:
        return "shutdown"
    if not cw & 0x8:
        return "switch on"
    return "enable operation"


def next_state(state: DriveState, command: str) -> DriveState:
    """The drive's state after ``command`` in ``state`` (CiA 402-2 figure 14, transitions 2-16; a
    command with no transition from ``state`` leaves it there). A fault is the caller's: FAULT is
    left only by a fault reset, to SWITCH_ON_DISABLED."""
    if state in (S.FAULT, S.FAULT_REACTION_ACTIVE):
        return S.SWITCH_ON_DISABLED if command == "fault reset" and state is S.FAULT else state
    if command in ("disable voltage",):
        return S.SWITCH_ON_DISABLED if state is not S.NOT_READY_TO_SWITCH_ON else state
    if command == "quick stop":
        if state is S.OPERATION_ENABLED:
            return S.QUICK_STOP_ACTIVE  # 11
        return S.SWITCH_ON_DISABLED if state in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON) else state  # 7, 10
    if state is S.QUICK_STOP_ACTIVE:
        return S.OPERATION_ENABLED if command == "enable operation" else state  # 16
    if command == "shutdown":
        return S.READY_TO_SWITCH_ON if state in (S.SWITCH_ON_DISABLED, S.SWITCHED_ON, S.OPERATION_ENABLED) else state
    if command == "switch on":
        return S.SWITCHED_ON if state in (S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED) else state  # 3, 5
    if command == "enable operation":
        # 4 (from SWITCHED_ON); from READY_TO_SWITCH_ON the drive passes SWITCHED_ON (3 + 4)
        return S.OPERATION_ENABLED if state in (S.SWITCHED_ON, S.READY_TO_SWITCH_ON) else state
    return state


def path_to_enabled(state: DriveState) -> list[int]:
    """The controlwords that bring a drive from ``state`` to OPERATION_ENABLED, one transition each
    (a FAULT first needs a fault reset: :data:`CW.FAULT_RESET`, not included)."""
    if state is S.OPERATION_ENABLED:
        return []
    if state is S.SWITCHED_ON:
        return [CW.ENABLE_OPERATION]
    if state is S.READY_TO_SWITCH_ON:
        return [CW.SWITCH_ON, CW.ENABLE_OPERATION]
    if state is S.QUICK_STOP_ACTIVE:
        return [CW.DISABLE_VOLTAGE, CW.SHUTDOWN, CW.SWITCH_ON, CW.ENABLE_OPERATION]
    return [CW.SHUTDOWN, CW.SWITCH_ON, CW.ENABLE_OPERATION]

"""The CiA 402 (IEC 61800-7-201) drive state machine: status-word decoding and stepping.

Pure tables and functions plus two procedures that are handed the register access
(``write_control(word)``, ``read_status() -> word``), a clock and a sleep, so they are tested
with a scripted transport and against the drive emulator alike. State from the status word
(bits 0-3, 5 and 6)::

    state                     mask    value     reached by (control word)
    not ready to switch on    0x004F  0x0000    (power-up; the drive leaves it by itself)
    switch on disabled        0x004F  0x0040    disable voltage 0x0000, or a fault reset
    ready to switch on        0x006F  0x0021    shutdown 0x0006
    switched on               0x006F  0x0023    switch on 0x0007
    operation enabled         0x006F  0x0027    enable operation 0x000F
    quick stop active         0x006F  0x0007    quick stop 0x0002
    fault reaction active     0x004F  0x000F    (a fault; the drive goes on to "fault")
    fault                     0x004F  0x0008    (a fault)

A fault is reset on the rising edge of control word bit 7 (0x0080), which takes the drive to
"switch on disabled". :func:`enable_operation` steps from wherever the drive is to "operation
enabled", one command at a time, each confirmed within ``timeout_s``; a transition that does
not happen raises :class:`rig.core.errors.DeviceTimeout` naming the state the drive is stuck in.
"""

from __future__ import annotations

import enum
from collections.abc import Callable

from rig.core.errors import DeviceFault, DeviceTimeout

__all__ = [
    "CW_DISABLE_VOLTAGE",
    "CW_ENABLE_OPERATION",
    "CW_FAULT_RESET",
    "CW_QUICK_STOP",
    "CW_SHUTDOWN",
    "CW_SWITCH_ON",
    "STATUS_WORD",
    "State",
    "enable_operation",
    "reset_fault",
    "state_of",
]

CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080

_COMMAND_NAMES = {
    CW_DISABLE_VOLTAGE: "disable voltage", CW_QUICK_STOP: "quick stop",
    CW_SHUTDOWN: "shutdown", CW_SWITCH_ON: "switch on",
    CW_ENABLE_OPERATION: "enable operation", CW_FAULT_RESET: "fault reset",
}


class State(enum.Enum):
    """The eight states of the CiA 402 power state machine."""

    NOT_READY = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


# The status word the emulator reports in each state (bit 4 voltage enabled, bit 5 quick stop
# inactive where the standard leaves them free; bit 9 "remote" is added by the emulator).
STATUS_WORD = {
    State.NOT_READY: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0021,
    State.SWITCHED_ON: 0x0033,
    State.OPERATION_ENABLED: 0x0037,
    State.QUICK_STOP_ACTIVE: 0x0017,
    State.FAULT_REACTION_ACTIVE: 0x001F,
    State.FAULT: 0x0008,
}


def state_of(word: int) -> State:
    """The state a status word reports."""
    w = word & 0x004F
    if w == 0x0000:
        return State.NOT_READY
    if w == 0x0040:
        return State.SWITCH_ON_DISABLED
    if w == 0x000F:
        return State.FAULT_REACTION_ACTIVE
    if w == 0x0008:
        return State.FAULT
    w = word & 0x006F
    return {0x0021: State.READY_TO_SWITCH_ON, 0x0023: State.SWITCHED_ON,
            0x0027: State.OPERATION_ENABLED, 0x0007: State.QUICK_STOP_ACTIVE,
            }.get(w, State.NOT_READY)


# From each state, the command that moves towards "operation enabled" and the state it gives.
_NEXT = {
    State.SWITCH_ON_DISABLED: (CW_SHUTDOWN, State.READY_TO_SWITCH_ON),
    State.READY_TO_SWITCH_ON: (CW_SWITCH_ON, State.SWITCHED_ON),
    State.SWITCHED_ON: (CW_ENABLE_OPERATION, State.OPERATION_ENABLED),
    State.QUICK_STOP_ACTIVE: (CW_ENABLE_OPERATION, State.OPERATION_ENABLED),
}

Write = Callable[[int], None]
Read = Callable[[], int]


def _wait(read: Read, want: set[State], *, after: str, timeout_s: float, poll_s: float,
          clock: Callable[[], float], sleep: Callable[[float], None], name: str,
          fault_ok: bool = False) -> State:
    deadline = clock() + timeout_s
    while True:
        word = read()
        st = state_of(word)
        if st in want:
            return st
        if st in (State.FAULT, State.FAULT_REACTION_ACTIVE) and not fault_ok:
            raise DeviceFault(name, f"drive went to '{st.value}' (status word 0x{word:04X}) "
                                    f"after {after}")
        if clock() >= deadline:
            targets = " or ".join(f"'{s.value}'" for s in sorted(want, key=lambda s: s.value))
            raise DeviceTimeout(name, f"drive stuck in state '{st.value}' (status word "
                                      f"0x{word:04X}) {timeout_s:g} s after {after}; expected "
                                      f"{targets}")
        sleep(poll_s)


def _after(word: int) -> str:
    return f"'{_COMMAND_NAMES.get(word, 'command')}' (control word 0x{word:04X})"


def enable_operation(write: Write, read: Read, *, timeout_s: float, poll_s: float,
                     clock: Callable[[], float], sleep: Callable[[float], None],
                     name: str = "actuator") -> list[State]:
    """Step the drive to "operation enabled"; returns the states passed through.

    :class:`DeviceFault` if the drive is (or goes) in fault (reset it first);
    :class:`DeviceTimeout` naming the stuck state if a transition does not happen in time.
    """
    st = _wait(read, set(State) - {State.NOT_READY}, after="power-up", timeout_s=timeout_s,
               poll_s=poll_s, clock=clock, sleep=sleep, name=name, fault_ok=True)
    path = [st]
    if st in (State.FAULT, State.FAULT_REACTION_ACTIVE):
        raise DeviceFault(name, f"drive in state '{st.value}': reset the fault first")
    while st is not State.OPERATION_ENABLED:
        command, target = _NEXT[st]
        write(command)
        st = _wait(read, {target}, after=_after(command), timeout_s=timeout_s, poll_s=poll_s,
                   clock=clock, sleep=sleep, name=name)
        path.append(st)
    return path


def reset_fault(write: Write, read: Read, *, timeout_s: float, poll_s: float,
                clock: Callable[[], float], sleep: Callable[[float], None],
                name: str = "actuator") -> bool:
    """Clear a latched fault by a rising edge of bit 7; ``False`` if there was none.

    Writes bit 7 low, then high, waits for "switch on disabled", then writes it low again
    (so the next reset is again an edge). :class:`DeviceTimeout` if the fault stays.
    """
    st = state_of(read())
    if st not in (State.FAULT, State.FAULT_REACTION_ACTIVE):
        return False
    write(CW_DISABLE_VOLTAGE)
    write(CW_FAULT_RESET)
    _wait(read, {State.SWITCH_ON_DISABLED}, after=_after(CW_FAULT_RESET), timeout_s=timeout_s,
          poll_s=poll_s, clock=clock, sleep=sleep, name=name, fault_ok=True)
    write(CW_DISABLE_VOLTAGE)
    return True

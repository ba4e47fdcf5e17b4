"""The CiA 402 drive profile as data: power states, controlword commands, transitions.

One table serves both sides of the bus: the master asks :func:`controlword_towards` for
the next controlword on the way to a target state, and a (simulated) drive asks
:func:`next_state` what a controlword does to it. References are to CiA 402-2 v4.1 (=
IEC 61800-7-201): §7.2 power drive system state machine (Figure 8, transitions 0..16),
Table 32 statusword state coding, Table 33 controlword command coding.

>>> decode_state(0x0627)
<Cia402State.OPERATION_ENABLED: 'operation enabled'>
>>> hex(controlword_towards(Cia402State.SWITCH_ON_DISABLED, Cia402State.OPERATION_ENABLED))
'0x6'
>>> next_state(Cia402State.SWITCHED_ON, Cia402Command.ENABLE_OPERATION)
(<Cia402State.OPERATION_ENABLED: 'operation enabled'>, 4)
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum, IntEnum, IntFlag
from typing import NamedTuple


class ObjectIndex(IntEnum):
    """Object dictionary indices the platform uses (CiA 301 §7.5, CiA 402-2 §8)."""

    DEVICE_TYPE = 0x1000  #: u32, CiA 301
    ERROR_REGISTER = 0x1001  #: u8, CiA 301 §7.5.2.2, bits: see :class:`ErrorRegister`
    MANUFACTURER_DEVICE_NAME = 0x1008  #: visible string, CiA 301
    MANUFACTURER_SOFTWARE_VERSION = 0x100A  #: visible string, CiA 301
    CONSUMER_HEARTBEAT_TIME = 0x1016  #: u32 per sub: node id << 16 | time (ms), CiA 301
    PRODUCER_HEARTBEAT_TIME = 0x1017  #: u16, ms, 0 = off, CiA 301 §7.5.2.31
    IDENTITY = 0x1018  #: record: vendor id, product code, revision, serial, CiA 301
    ERROR_BEHAVIOUR = 0x1029  #: u8 array, sub 1 communication error, CiA 301 §7.5.2.42
    RPDO1_COMMUNICATION = 0x1400  #: CiA 301 §7.5.2.35
    RPDO1_MAPPING = 0x1600  #: CiA 301 §7.5.2.36
    TPDO1_COMMUNICATION = 0x1800  #: CiA 301 §7.5.2.37
    TPDO1_MAPPING = 0x1A00  #: CiA 301 §7.5.2.38
    ABORT_CONNECTION_OPTION_CODE = 0x6007  #: i16, reaction to a communication error
    ERROR_CODE = 0x603F  #: u16, last error (the EMCY error code)
    CONTROLWORD = 0x6040  #: u16
    STATUSWORD = 0x6041  #: u16
    QUICK_STOP_OPTION_CODE = 0x605A  #: i16, see :class:`QuickStopOption`
    FAULT_REACTION_OPTION_CODE = 0x605E  #: i16, 0 disable, 1 slow down, 2 quick stop ramp
    MODES_OF_OPERATION = 0x6060  #: i8, see :class:`OperationMode`
    MODES_OF_OPERATION_DISPLAY = 0x6061  #: i8
    POSITION_DEMAND_VALUE = 0x6062  #: i32, counts
    POSITION_ACTUAL_VALUE = 0x6064  #: i32, counts
    FOLLOWING_ERROR_WINDOW = 0x6065  #: u32, counts, 0xFFFFFFFF = monitoring off
    FOLLOWING_ERROR_TIME_OUT = 0x6066  #: u16, ms
    VELOCITY_ACTUAL_VALUE = 0x606C  #: i32, counts/s
    TARGET_POSITION = 0x607A  #: i32, counts
    SOFTWARE_POSITION_LIMIT = 0x607D  #: record: sub 1 min, sub 2 max, i32 counts
    PROFILE_DECELERATION = 0x6084  #: u32, counts/s² (the slow-down ramp)
    QUICK_STOP_DECELERATION = 0x6085  #: u32, counts/s²
    INTERPOLATION_TIME_PERIOD = 0x60C2  #: record: sub 1 value (u8), sub 2 index (i8): v·10^i s
    FOLLOWING_ERROR_ACTUAL_VALUE = 0x60F4  #: i32, counts
    SUPPORTED_DRIVE_MODES = 0x6502  #: u32, bit 7 = cyclic synchronous position


#: Sub-indices of the records above.
SOFTWARE_POSITION_LIMIT_MIN_SUB = 1
SOFTWARE_POSITION_LIMIT_MAX_SUB = 2
INTERPOLATION_PERIOD_VALUE_SUB = 1
INTERPOLATION_PERIOD_INDEX_SUB = 2
#: 0x6065 value that switches following-error monitoring off (CiA 402-2 §11.3.3).
FOLLOWING_ERROR_WINDOW_OFF = 0xFFFFFFFF


class OperationMode(IntEnum):
    """Modes of operation, object 0x6060 (CiA 402-2 §7.4.4, Table 41), the ones we know."""

    NO_MODE = 0
    PROFILE_POSITION = 1
    HOMING = 6
    INTERPOLATED_POSITION = 7
    CYCLIC_SYNCHRONOUS_POSITION = 8  #: CSP, the mode the platform runs in
    CYCLIC_SYNCHRONOUS_VELOCITY = 9
    CYCLIC_SYNCHRONOUS_TORQUE = 10


class QuickStopOption(IntEnum):
    """Quick stop option code 0x605A (CiA 402-2 §7.4.2, Table 35)."""

    DISABLE_DRIVE = 0  #: disable drive function (transition 12 at once)
    SLOW_DOWN_RAMP = 1  #: stop on 0x6084, then switch on disabled
    QUICK_STOP_RAMP = 2  #: stop on 0x6085, then switch on disabled
    CURRENT_LIMIT = 3  #: stop at the current limit, then switch on disabled
    VOLTAGE_LIMIT = 4  #: stop at the voltage limit, then switch on disabled
    SLOW_DOWN_RAMP_STAY = 5  #: as 1, then stay in quick stop active
    QUICK_STOP_RAMP_STAY = 6  #: as 2, then stay in quick stop active
    CURRENT_LIMIT_STAY = 7  #: as 3, then stay in quick stop active
    VOLTAGE_LIMIT_STAY = 8  #: as 4, then stay in quick stop active

    @property
    def stays_in_quick_stop(self) -> bool:
        """True if the drive holds in quick stop active (then transition 16 is allowed)."""
        return self >= QuickStopOption.SLOW_DOWN_RAMP_STAY


class Statusword(IntFlag):
    """Statusword 0x6041 bits (CiA 402-2 §7.4.3, Table 31); bits 12/13 as in CSP mode."""

    READY_TO_SWITCH_ON = 0x0001
    SWITCHED_ON = 0x0002
    OPERATION_ENABLED = 0x0004
    FAULT = 0x0008
    VOLTAGE_ENABLED = 0x0010
    QUICK_STOP = 0x0020  #: 1 = quick stop NOT active
    SWITCH_ON_DISABLED = 0x0040
    WARNING = 0x0080
    REMOTE = 0x0200
    TARGET_REACHED = 0x0400
    INTERNAL_LIMIT_ACTIVE = 0x0800
    DRIVE_FOLLOWS_COMMAND = 0x1000  #: CSP: target position is being followed
    FOLLOWING_ERROR = 0x2000  #: CSP: following error beyond 0x6065 for 0x6066 ms


class Controlword(IntFlag):
    """Controlword 0x6040 bits (CiA 402-2 §7.4.1, Table 30)."""

    SWITCH_ON = 0x0001
    ENABLE_VOLTAGE = 0x0002
    QUICK_STOP = 0x0004  #: 0 = quick stop requested
    ENABLE_OPERATION = 0x0008
    FAULT_RESET = 0x0080  #: acts on the rising edge
    HALT = 0x0100


class Cia402State(Enum):
    """Power drive system states (CiA 402-2 §7.2, Figure 8).

    ``START`` is the figure's initial pseudo-state; no statusword shows it.
    """

    START = 'start'
    NOT_READY_TO_SWITCH_ON = 'not ready to switch on'
    SWITCH_ON_DISABLED = 'switch on disabled'
    READY_TO_SWITCH_ON = 'ready to switch on'
    SWITCHED_ON = 'switched on'
    OPERATION_ENABLED = 'operation enabled'
    QUICK_STOP_ACTIVE = 'quick stop active'
    FAULT_REACTION_ACTIVE = 'fault reaction active'
    FAULT = 'fault'

    @property
    def statusword(self) -> int:
        """The state's statusword pattern (the masked bits only; 0 for START)."""
        return STATUSWORD_PATTERNS[self].value if self in STATUSWORD_PATTERNS else 0

    @property
    def power_enabled(self) -> bool:
        """True where the drive powers the motor: operation enabled, quick stop, fault reaction."""
        return self in (
            Cia402State.OPERATION_ENABLED,
            Cia402State.QUICK_STOP_ACTIVE,
            Cia402State.FAULT_REACTION_ACTIVE,
        )


class BitPattern(NamedTuple):
    """``word & mask == value``."""

    mask: int
    value: int

    def matches(self, word: int) -> bool:
        """Return True if ``word`` shows this pattern."""
        return word & self.mask == self.value


#: Statusword state coding (CiA 402-2 Table 32): x = bits outside the mask.
STATUSWORD_PATTERNS: dict[Cia402State, BitPattern] = {
    Cia402State.NOT_READY_TO_SWITCH_ON: BitPattern(0x4F, 0x00),  # xxxx xxxx x0xx 0000
    Cia402State.SWITCH_ON_DISABLED: BitPattern(0x4F, 0x40),  # xxxx xxxx x1xx 0000
    Cia402State.READY_TO_SWITCH_ON: BitPattern(0x6F, 0x21),  # xxxx xxxx x01x 0001
    Cia402State.SWITCHED_ON: BitPattern(0x6F, 0x23),  # xxxx xxxx x01x 0011
    Cia402State.OPERATION_ENABLED: BitPattern(0x6F, 0x27),  # xxxx xxxx x01x 0111
    Cia402State.QUICK_STOP_ACTIVE: BitPattern(0x6F, 0x07),  # xxxx xxxx x00x 0111
    Cia402State.FAULT_REACTION_ACTIVE: BitPattern(0x4F, 0x0F),  # xxxx xxxx x0xx 1111
    Cia402State.FAULT: BitPattern(0x4F, 0x08),  # xxxx xxxx x0xx 1000
}


class Cia402Command(IntEnum):
    """Device control commands (CiA 402-2 Table 33); the value is the controlword to send.

    ``DISABLE_OPERATION`` has the bit pattern of ``SWITCH_ON`` (0x07) and is its alias:
    what it does depends on the state (transition 3 from ready to switch on, 5 from
    operation enabled). ``FAULT_RESET`` acts on the rising edge of bit 7 only.
    """

    DISABLE_VOLTAGE = 0x00  #: transitions 7, 9, 10, 12
    QUICK_STOP = 0x02  #: transitions 7, 10, 11
    SHUTDOWN = 0x06  #: transitions 2, 6, 8
    SWITCH_ON = 0x07  #: transition 3
    DISABLE_OPERATION = 0x07  #: transition 5 (alias of SWITCH_ON)
    ENABLE_OPERATION = 0x0F  #: transitions 4, 16 (and 3 + 4 from ready to switch on)
    FAULT_RESET = 0x80  #: transition 15, on the rising edge of bit 7


#: Controlword command coding (CiA 402-2 Table 33) with bit 7 clear; x = bits outside the
#: mask. Mutually exclusive; checked in this order.
CONTROLWORD_PATTERNS: dict[Cia402Command, BitPattern] = {
    Cia402Command.DISABLE_VOLTAGE: BitPattern(0x82, 0x00),  # 0xxx xx0x
    Cia402Command.QUICK_STOP: BitPattern(0x86, 0x02),  # 0xxx x01x
    Cia402Command.SHUTDOWN: BitPattern(0x87, 0x06),  # 0xxx x110
    Cia402Command.SWITCH_ON: BitPattern(0x8F, 0x07),  # 0xxx 0111 (= disable operation)
    Cia402Command.ENABLE_OPERATION: BitPattern(0x8F, 0x0F),  # 0xxx 1111
}


class Cia402Event(Enum):
    """Internal events of the drive that trigger the automatic transitions."""

    POWER_ON = 'power on'  #: transition 0
    SELF_TEST_DONE = 'initialisation done'  #: transition 1
    FAULT = 'fault detected'  #: transition 13
    FAULT_REACTION_DONE = 'fault reaction completed'  #: transition 14
    QUICK_STOP_DONE = 'quick stop completed'  #: transition 12 for 0x605A = 0..4


Trigger = Cia402Command | Cia402Event
_S = Cia402State
_C = Cia402Command
_E = Cia402Event

#: The state machine (CiA 402-2 Figure 8): (from, command or event) -> (to, transition).
TRANSITIONS: dict[tuple[Cia402State, Trigger], tuple[Cia402State, int]] = {
    (_S.START, _E.POWER_ON): (_S.NOT_READY_TO_SWITCH_ON, 0),
    (_S.NOT_READY_TO_SWITCH_ON, _E.SELF_TEST_DONE): (_S.SWITCH_ON_DISABLED, 1),
    (_S.SWITCH_ON_DISABLED, _C.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 2),
    (_S.READY_TO_SWITCH_ON, _C.SWITCH_ON): (_S.SWITCHED_ON, 3),
    # Table 33: "switch on + enable operation" from ready to switch on is 3 then 4.
    (_S.READY_TO_SWITCH_ON, _C.ENABLE_OPERATION): (_S.SWITCHED_ON, 3),
    (_S.SWITCHED_ON, _C.ENABLE_OPERATION): (_S.OPERATION_ENABLED, 4),
    (_S.OPERATION_ENABLED, _C.DISABLE_OPERATION): (_S.SWITCHED_ON, 5),
    (_S.SWITCHED_ON, _C.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 6),
    (_S.READY_TO_SWITCH_ON, _C.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 7),
    (_S.READY_TO_SWITCH_ON, _C.QUICK_STOP): (_S.SWITCH_ON_DISABLED, 7),
    (_S.OPERATION_ENABLED, _C.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 8),
    (_S.OPERATION_ENABLED, _C.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 9),
    (_S.SWITCHED_ON, _C.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 10),
    (_S.SWITCHED_ON, _C.QUICK_STOP): (_S.SWITCH_ON_DISABLED, 10),
    (_S.OPERATION_ENABLED, _C.QUICK_STOP): (_S.QUICK_STOP_ACTIVE, 11),
    (_S.QUICK_STOP_ACTIVE, _C.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 12),
    (_S.QUICK_STOP_ACTIVE, _E.QUICK_STOP_DONE): (_S.SWITCH_ON_DISABLED, 12),
    **{
        (state, _E.FAULT): (_S.FAULT_REACTION_ACTIVE, 13)
        for state in (
            _S.NOT_READY_TO_SWITCH_ON,
            _S.SWITCH_ON_DISABLED,
            _S.READY_TO_SWITCH_ON,
            _S.SWITCHED_ON,
            _S.OPERATION_ENABLED,
            _S.QUICK_STOP_ACTIVE,
        )
    },
    (_S.FAULT_REACTION_ACTIVE, _E.FAULT_REACTION_DONE): (_S.FAULT, 14),
    (_S.FAULT, _C.FAULT_RESET): (_S.SWITCH_ON_DISABLED, 15),
    # Only allowed when 0x605A is 5..8 (the drive stays in quick stop active).
    (_S.QUICK_STOP_ACTIVE, _C.ENABLE_OPERATION): (_S.OPERATION_ENABLED, 16),
}


class Cia402Error(ValueError):
    """A statusword no state matches, or a state that cannot be reached by commands."""


def decode_state(statusword: int) -> Cia402State:
    """Power state shown by a statusword (CiA 402-2 Table 32).

    >>> decode_state(0x0250)
    <Cia402State.SWITCH_ON_DISABLED: 'switch on disabled'>
    """
    for state, pattern in STATUSWORD_PATTERNS.items():
        if pattern.matches(statusword):
            return state
    raise Cia402Error(f'statusword 0x{statusword:04X} matches no CiA 402 state')


def decode_command(controlword: int, previous_controlword: int = 0) -> Cia402Command | None:
    """Command in ``controlword``, given the one before (for the fault reset edge).

    Bit 7 set: ``FAULT_RESET`` on its rising edge, else ``None`` (no command while held).

    >>> decode_command(0x80, 0x00)
    <Cia402Command.FAULT_RESET: 128>
    >>> decode_command(0x0F) is Cia402Command.ENABLE_OPERATION
    True
    """
    if controlword & Controlword.FAULT_RESET:
        return None if previous_controlword & Controlword.FAULT_RESET else _C.FAULT_RESET
    for command, pattern in CONTROLWORD_PATTERNS.items():
        if pattern.matches(controlword):
            return command
    raise AssertionError('unreachable: the command patterns cover all words')  # pragma: no cover


def next_state(
    state: Cia402State, trigger: Trigger, quick_stop_option: int = QuickStopOption.QUICK_STOP_RAMP
) -> tuple[Cia402State, int | None]:
    """Slave side: the state after ``trigger`` and the transition number (None: no change).

    Transition 16 is taken only when ``quick_stop_option`` stays in quick stop active.

    >>> next_state(Cia402State.OPERATION_ENABLED, Cia402Command.QUICK_STOP)
    (<Cia402State.QUICK_STOP_ACTIVE: 'quick stop active'>, 11)
    >>> next_state(Cia402State.FAULT, Cia402Command.ENABLE_OPERATION)
    (<Cia402State.FAULT: 'fault'>, None)
    """
    found = TRANSITIONS.get((state, trigger))
    if found is None:
        return state, None
    if found[1] == 16 and not QuickStopOption(quick_stop_option).stays_in_quick_stop:
        return state, None
    return found


def _first_commands() -> Mapping[tuple[Cia402State, Cia402State], Cia402Command]:
    """For every (from, to) pair: the command of the first step of a shortest path."""
    edges: dict[Cia402State, list[tuple[Cia402Command, Cia402State]]] = {s: [] for s in _S}
    # Order of preference among equally short paths: the table's command order.
    for command in (
        _C.DISABLE_VOLTAGE,
        _C.FAULT_RESET,
        _C.SHUTDOWN,
        _C.SWITCH_ON,
        _C.ENABLE_OPERATION,
        _C.QUICK_STOP,
    ):
        for (source, trigger), (target, _number) in TRANSITIONS.items():
            if trigger is command and (command, target) not in edges[source]:
                edges[source].append((command, target))
    table: dict[tuple[Cia402State, Cia402State], Cia402Command] = {}
    for origin in _S:
        queue: deque[tuple[Cia402State, Cia402Command]] = deque(
            (target, command) for command, target in edges[origin]
        )
        seen = {origin}
        while queue:
            reached, first = queue.popleft()
            if reached in seen:
                continue
            seen.add(reached)
            table[origin, reached] = first
            queue.extend((target, first) for _c, target in edges[reached])
    return table


#: Precomputed first commands of the shortest command paths between states.
_FIRST_COMMAND = _first_commands()


def controlword_towards(state: Cia402State, target: Cia402State) -> int:
    """Master side: the controlword to send now, in ``state``, to get towards ``target``.

    States left automatically (start, not ready to switch on, fault reaction active) need
    no command: the answer is disable voltage (0x00), which also prepares the rising edge
    of a later fault reset. In ``target`` itself the answer holds it (the command that
    entered it). Raises :class:`Cia402Error` for a target no command reaches (fault,
    fault reaction active, not ready to switch on, start).

    >>> hex(controlword_towards(Cia402State.FAULT, Cia402State.OPERATION_ENABLED))
    '0x80'
    >>> hex(controlword_towards(Cia402State.OPERATION_ENABLED, Cia402State.OPERATION_ENABLED))
    '0xf'
    """
    if target in _AUTOMATIC_ONLY:
        raise Cia402Error(f'no controlword leads to {target.value}')
    if state in _AUTOMATIC_ONLY:
        return int(_C.DISABLE_VOLTAGE)
    if state is target:
        return int(HOLD_COMMANDS[target])
    command = _FIRST_COMMAND.get((state, target))
    if command is None:
        raise Cia402Error(f'no controlword leads from {state.value} to {target.value}')
    return int(command)


_AUTOMATIC_ONLY = frozenset({_S.START, _S.NOT_READY_TO_SWITCH_ON, _S.FAULT_REACTION_ACTIVE})

#: The controlword that keeps a drive in each commandable state.
HOLD_COMMANDS: dict[Cia402State, Cia402Command] = {
    _S.SWITCH_ON_DISABLED: _C.DISABLE_VOLTAGE,
    _S.READY_TO_SWITCH_ON: _C.SHUTDOWN,
    _S.SWITCHED_ON: _C.SWITCH_ON,
    _S.OPERATION_ENABLED: _C.ENABLE_OPERATION,
    _S.QUICK_STOP_ACTIVE: _C.QUICK_STOP,
    _S.FAULT: _C.DISABLE_VOLTAGE,
}


@dataclass(frozen=True)
class CommandResult:
    """What a controlword did to a drive: the states passed and the transitions taken."""

    state: Cia402State
    transitions: tuple[int, ...]


def apply_controlword(
    state: Cia402State,
    controlword: int,
    previous_controlword: int = 0,
    quick_stop_option: int = QuickStopOption.QUICK_STOP_RAMP,
) -> CommandResult:
    """Slave side: apply a controlword until it changes nothing more (3 + 4 in one go).

    >>> apply_controlword(Cia402State.READY_TO_SWITCH_ON, 0x0F)
    CommandResult(state=<Cia402State.OPERATION_ENABLED: 'operation enabled'>, transitions=(3, 4))
    """
    command = decode_command(controlword, previous_controlword)
    taken: list[int] = []
    if command is None:
        return CommandResult(state, ())
    for _step in range(2):
        state, number = next_state(state, command, quick_stop_option)
        if number is None:
            break
        taken.append(number)
        if command is _C.FAULT_RESET:
            break  # an edge acts once
    return CommandResult(state, tuple(taken))

"""The CiA 402 tables, against the spec's numbers and the canopen package's p402 tables."""

import pytest
from canopen.profiles.p402 import State402
from hypothesis import given
from hypothesis import strategies as st

from spheroplat_ros.core.can.cia402 import (
    CONTROLWORD_PATTERNS,
    STATUSWORD_PATTERNS,
    TRANSITIONS,
    Cia402Command,
    Cia402Error,
    Cia402Event,
    Cia402State,
    ObjectIndex,
    QuickStopOption,
    apply_controlword,
    controlword_towards,
    decode_command,
    decode_state,
    next_state,
)

S = Cia402State
BY_CANOPEN_NAME = {s.value.upper(): s for s in S}
COMMANDABLE = [
    S.SWITCH_ON_DISABLED,
    S.READY_TO_SWITCH_ON,
    S.SWITCHED_ON,
    S.OPERATION_ENABLED,
    S.QUICK_STOP_ACTIVE,
]


def test_masks_are_the_contract_and_canopen_p402():
    ours = {s.value.upper(): (p.mask, p.value) for s, p in STATUSWORD_PATTERNS.items()}
    assert ours == State402.SW_MASK


def test_every_transition_number_once_or_more():
    numbers = {number for _to, number in TRANSITIONS.values()}
    assert numbers == set(range(17))


def test_object_indices():
    assert ObjectIndex.CONTROLWORD == 0x6040 and ObjectIndex.STATUSWORD == 0x6041
    assert ObjectIndex.MODES_OF_OPERATION == 0x6060 and ObjectIndex.TARGET_POSITION == 0x607A
    assert ObjectIndex.POSITION_ACTUAL_VALUE == 0x6064
    assert ObjectIndex.INTERPOLATION_TIME_PERIOD == 0x60C2
    assert ObjectIndex.PRODUCER_HEARTBEAT_TIME == 0x1017
    assert ObjectIndex.CONSUMER_HEARTBEAT_TIME == 0x1016
    assert ObjectIndex.SOFTWARE_POSITION_LIMIT == 0x607D
    assert ObjectIndex.FOLLOWING_ERROR_WINDOW == 0x6065
    assert ObjectIndex.QUICK_STOP_OPTION_CODE == 0x605A
    assert ObjectIndex.ERROR_REGISTER == 0x1001 and ObjectIndex.ERROR_CODE == 0x603F


@given(st.integers(0, 0xFFFF))
def test_statusword_decodes_to_the_one_matching_state(statusword):
    matching = [s for s, p in STATUSWORD_PATTERNS.items() if p.matches(statusword)]
    assert len(matching) <= 1
    if matching:
        assert decode_state(statusword) is matching[0]
    else:
        with pytest.raises(Cia402Error):
            decode_state(statusword)


@pytest.mark.parametrize(
    ('statusword', 'state'),
    [
        (0x0000, S.NOT_READY_TO_SWITCH_ON),
        (0x0250, S.SWITCH_ON_DISABLED),
        (0x0231, S.READY_TO_SWITCH_ON),
        (0x0233, S.SWITCHED_ON),
        (0x1637, S.OPERATION_ENABLED),
        (0x0217, S.QUICK_STOP_ACTIVE),
        (0x021F, S.FAULT_REACTION_ACTIVE),
        (0x0218, S.FAULT),
    ],
)
def test_typical_statuswords(statusword, state):
    assert decode_state(statusword) is state
    assert state.statusword & STATUSWORD_PATTERNS[state].mask == state.statusword


@given(st.integers(0, 0xFFFF).filter(lambda w: not w & 0x80))
def test_controlword_patterns_partition_the_words(controlword):
    matching = [c for c, p in CONTROLWORD_PATTERNS.items() if p.matches(controlword)]
    assert len(matching) == 1
    assert decode_command(controlword) is matching[0]


def test_fault_reset_is_an_edge():
    assert decode_command(0x80, 0x00) is Cia402Command.FAULT_RESET
    assert decode_command(0x80, 0x80) is None
    assert decode_command(0x8F, 0x0F) is Cia402Command.FAULT_RESET
    assert apply_controlword(S.FAULT, 0x80, 0x80).state is S.FAULT
    assert apply_controlword(S.FAULT, 0x80, 0x00).transitions == (15,)


def test_command_values():
    c = Cia402Command
    assert (
        c.SHUTDOWN,
        c.SWITCH_ON,
        c.ENABLE_OPERATION,
        c.DISABLE_VOLTAGE,
        c.QUICK_STOP,
        c.DISABLE_OPERATION,
        c.FAULT_RESET,
    ) == (0x06, 0x07, 0x0F, 0x00, 0x02, 0x07, 0x80)


def test_canopen_transition_table_agrees():
    """Every command transition of canopen's p402 table does the same here."""
    for (source, target), controlword in State402.TRANSITIONTABLE.items():
        if source == 'START' or (
            controlword == 0x00 and source in ('NOT READY TO SWITCH ON', 'FAULT REACTION ACTIVE')
        ):
            continue  # automatic transitions 0, 1, 14: events, not commands
        result = apply_controlword(
            BY_CANOPEN_NAME[source], controlword, 0, QuickStopOption.QUICK_STOP_RAMP_STAY
        )
        assert result.state is BY_CANOPEN_NAME[target], (source, target, hex(controlword))


def test_automatic_transitions():
    assert next_state(S.START, Cia402Event.POWER_ON) == (S.NOT_READY_TO_SWITCH_ON, 0)
    assert next_state(S.NOT_READY_TO_SWITCH_ON, Cia402Event.SELF_TEST_DONE) == (
        S.SWITCH_ON_DISABLED,
        1,
    )
    for state in COMMANDABLE:
        assert next_state(state, Cia402Event.FAULT) == (S.FAULT_REACTION_ACTIVE, 13)
    assert next_state(S.FAULT_REACTION_ACTIVE, Cia402Event.FAULT_REACTION_DONE) == (S.FAULT, 14)
    assert next_state(S.QUICK_STOP_ACTIVE, Cia402Event.QUICK_STOP_DONE) == (
        S.SWITCH_ON_DISABLED,
        12,
    )


def test_transition_16_only_when_staying_in_quick_stop():
    qsa, enable = S.QUICK_STOP_ACTIVE, Cia402Command.ENABLE_OPERATION
    assert next_state(qsa, enable, QuickStopOption.QUICK_STOP_RAMP) == (qsa, None)
    assert next_state(qsa, enable, QuickStopOption.QUICK_STOP_RAMP_STAY) == (
        S.OPERATION_ENABLED,
        16,
    )


def test_enable_sequence_0x06_0x07_0x0f():
    state = S.SWITCH_ON_DISABLED
    seen = []
    for cw in (0x06, 0x07, 0x0F):
        result = apply_controlword(state, cw)
        state = result.state
        seen.append((state, result.transitions))
    assert seen == [
        (S.READY_TO_SWITCH_ON, (2,)),
        (S.SWITCHED_ON, (3,)),
        (S.OPERATION_ENABLED, (4,)),
    ]


@pytest.mark.parametrize('origin', [*COMMANDABLE, S.FAULT])
@pytest.mark.parametrize('target', COMMANDABLE)
def test_controlword_towards_reaches_every_target(origin, target):
    option = QuickStopOption.QUICK_STOP_RAMP_STAY  # keep quick stop active reachable
    state, previous = origin, 0
    for _ in range(6):
        if state is target:
            break
        cw = controlword_towards(state, target)
        state = apply_controlword(state, cw, previous, option).state
        previous = cw
    assert state is target
    # Holding: the answer in the target keeps it there.
    cw = controlword_towards(state, target)
    assert apply_controlword(state, cw, previous, option).state is target


def test_controlword_towards_refuses_automatic_targets():
    for target in (S.FAULT, S.FAULT_REACTION_ACTIVE, S.NOT_READY_TO_SWITCH_ON, S.START):
        with pytest.raises(Cia402Error):
            controlword_towards(S.OPERATION_ENABLED, target)
    assert controlword_towards(S.FAULT_REACTION_ACTIVE, S.OPERATION_ENABLED) == 0x00

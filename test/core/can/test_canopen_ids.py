"""COB-ID arithmetic, checked by round trips and against four real CANopen bus traces."""

import collections
from pathlib import Path

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from spheroplat_ros.core.can import pdo
from spheroplat_ros.core.can.canopen_ids import (
    COB_ID_BASES,
    CobFunction,
    NmtCommand,
    NmtState,
    cob_id,
    split_cob_id,
)

from conftest import EXTDATA

TRACES = EXTDATA / 'canopen' / 'hilch_traces'
PER_NODE = [f for f in CobFunction if f.per_node]
BROADCAST = [
    CobFunction.NMT,
    CobFunction.SYNC,
    CobFunction.TIME,
    CobFunction.LSS_SLAVE,
    CobFunction.LSS_MASTER,
]


def test_spec_values():
    # CiA 301 Table 74 and the team contract.
    assert cob_id(CobFunction.NMT) == 0x000
    assert cob_id(CobFunction.SYNC) == 0x080
    assert cob_id(CobFunction.EMCY, 1) == 0x081
    assert cob_id(CobFunction.TPDO1, 2) == 0x182
    assert cob_id(CobFunction.RPDO1, 1) == 0x201
    assert cob_id(CobFunction.SDO_TX, 1) == 0x581
    assert cob_id(CobFunction.SDO_RX, 1) == 0x601
    assert cob_id(CobFunction.HEARTBEAT, 127) == 0x77F
    assert [int(c) for c in NmtCommand] == [0x01, 0x02, 0x80, 0x81, 0x82]
    assert NmtState.BOOT_UP == 0x00 and NmtState.STOPPED == 0x04
    assert NmtState.OPERATIONAL == 0x05 and NmtState.PRE_OPERATIONAL == 0x7F


@given(st.sampled_from(PER_NODE), st.integers(1, 127))
def test_round_trip_per_node(function, node_id):
    assert split_cob_id(cob_id(function, node_id)) == (function, node_id)


@pytest.mark.parametrize('function', BROADCAST)
def test_round_trip_broadcast(function):
    assert split_cob_id(cob_id(function)) == (function, 0)


@given(st.integers(0, 0x7FF))
def test_split_is_total_and_consistent(arbitration_id):
    function, node_id = split_cob_id(arbitration_id)
    if function is CobFunction.UNKNOWN:
        assert node_id == 0
        assert arbitration_id not in {COB_ID_BASES[f] for f in BROADCAST}
    else:
        assert cob_id(function, node_id) == arbitration_id


@pytest.mark.parametrize('node_id', [0, 128, -1])
def test_bad_node_ids(node_id):
    with pytest.raises(ValueError):
        cob_id(CobFunction.TPDO1, node_id)


def test_unknown_ids():
    assert split_cob_id(0x180)[0] is CobFunction.UNKNOWN  # TPDO1 of node 0
    assert split_cob_id(0x7EA)[0] is CobFunction.UNKNOWN
    assert split_cob_id(0x181, is_extended_id=True)[0] is CobFunction.UNKNOWN
    with pytest.raises(ValueError):
        cob_id(CobFunction.SYNC, 3)


# --------------------------------------------------------------------------- real traces
def _read(name: str) -> list[can.Message]:
    return list(can.LogReader(TRACES / f'{name}.log'))


def _classify(messages: list[can.Message]) -> dict[CobFunction, list[tuple[int, can.Message]]]:
    out: dict[CobFunction, list[tuple[int, can.Message]]] = collections.defaultdict(list)
    for msg in messages:
        function, node_id = split_cob_id(msg.arbitration_id, msg.is_extended_id)
        out[function].append((node_id, msg))
    return out


@pytest.fixture(scope='module')
def traces() -> dict[str, dict[CobFunction, list[tuple[int, can.Message]]]]:
    return {name: _classify(_read(name)) for name in ('pcan1', 'pcan2', 'pcan3', 'ixxat1')}


def _heartbeats(frames) -> dict[int, set[NmtState]]:
    states: dict[int, set[NmtState]] = collections.defaultdict(set)
    for node_id, msg in frames[CobFunction.HEARTBEAT]:
        if not msg.is_remote_frame:
            states[node_id].add(pdo.decode_heartbeat(msg.data))
    return states


def test_frame_counts_as_sources_md_says():
    counts = {name: len(_read(name)) for name in ('pcan1', 'pcan2', 'pcan3', 'ixxat1')}
    assert counts == {'pcan1': 11283, 'pcan2': 6968, 'pcan3': 45422, 'ixxat1': 781}


def test_pcan1(traces):
    frames = traces['pcan1']
    # NMT reset-node sweep to nodes 0..127 (all but node 1, whose heartbeat never stops:
    # the recording's own master), then NMT start.
    nmt = [pdo.decode_nmt(m.data) for _n, m in frames[CobFunction.NMT]]
    reset_targets = {f.node_id for f in nmt if f.command is NmtCommand.RESET_NODE}
    assert reset_targets == set(range(128)) - {1}
    assert any(f.command is NmtCommand.START for f in nmt)
    # Heartbeats of nodes 0x01, 0x0F, 0x28, 0x5A with boot-up, pre-operational, operational.
    states = _heartbeats(frames)
    assert set(states) == {0x01, 0x0F, 0x28, 0x5A}
    assert set().union(*states.values()) == {
        NmtState.BOOT_UP,
        NmtState.PRE_OPERATIONAL,
        NmtState.OPERATIONAL,
    }
    # ≈3.5k SDO frames, always 8 bytes; TIME; non-CANopen ids 0x10A and 0x7EA.
    sdo = frames[CobFunction.SDO_RX] + frames[CobFunction.SDO_TX]
    assert 3000 < len(frames[CobFunction.SDO_RX]) < 4000
    assert all(len(m.data) == 8 for _n, m in sdo)
    sdo_aborts = [m for _n, m in frames[CobFunction.SDO_TX] if m.data[0] == 0x80]
    assert sdo_aborts  # SOURCES.md: aborts
    assert frames[CobFunction.TIME]
    assert {m.arbitration_id for _n, m in frames[CobFunction.UNKNOWN]} == {0x10A, 0x7EA}
    assert {n for n, _m in frames[CobFunction.TPDO1]} <= set(states)
    assert CobFunction.SYNC not in frames  # no SYNC in any trace (SOURCES.md)


def test_pcan2_node_guarding(traces):
    frames = traces['pcan2']
    rtr = [(n, m) for n, m in frames[CobFunction.HEARTBEAT] if m.is_remote_frame]
    assert rtr and {m.arbitration_id for _n, m in rtr} == {0x70A}
    replies = [
        m.data[0] for n, m in frames[CobFunction.HEARTBEAT] if n == 0x0A and not m.is_remote_frame
    ]
    toggles = [b >> 7 for b in replies]
    assert 0 in toggles and 1 in toggles  # the guarding toggle bit alternates...
    assert {pdo.decode_heartbeat(bytes([b])) for b in replies} == {NmtState.OPERATIONAL}
    assert {n for n, _m in frames[CobFunction.TPDO1]} == {0x0F}
    assert frames[CobFunction.TPDO2] and frames[CobFunction.TPDO3]


def test_pcan3(traces):
    frames = traces['pcan3']
    assert len(_heartbeats(frames)) == 11  # 11 NMT slaves
    assert len(frames[CobFunction.NMT]) == 1580
    ((node_id, msg),) = frames[CobFunction.EMCY]
    emcy = pdo.decode_emcy(msg.data)
    assert (node_id, emcy.error_code, emcy.error_register) == (0x0F, 0x8130, 0x01)
    assert emcy.description == 'life guard error or heartbeat error'
    # A few malformed NMT frames in the recording: the decoder refuses, never guesses.
    bad = 0
    for _n, m in frames[CobFunction.NMT]:
        try:
            pdo.decode_nmt(m.data)
        except pdo.FrameError:
            bad += 1
    assert bad == 4
    assert 9000 < len(frames[CobFunction.SDO_RX]) + len(frames[CobFunction.SDO_TX]) < 11000


def test_ixxat1(traces):
    frames = traces['ixxat1']
    nmt = {pdo.decode_nmt(m.data).command for _n, m in frames[CobFunction.NMT]}
    assert {NmtCommand.RESET_COMMUNICATION, NmtCommand.START} <= nmt
    assert NmtState.BOOT_UP in _heartbeats(frames)[3]
    emcys = [(n, m) for n, m in frames[CobFunction.EMCY] if m.arbitration_id == 0x083]
    decoded = [pdo.decode_emcy(m.data) for _n, m in emcys if len(m.data) == 8]
    assert any(e.error_code == 0x8120 for e in decoded)  # CAN in error passive mode
    assert any(e.is_reset for e in decoded)
    with pytest.raises(pdo.FrameError):
        pdo.decode_emcy(b'')  # the trace's zero-length EMCYs
    for function in (CobFunction.TPDO1, CobFunction.TPDO2, CobFunction.TPDO3, CobFunction.TPDO4):
        assert {n for n, _m in frames[function]} == {3, 9}
    assert {m.arbitration_id for _n, m in frames[CobFunction.RPDO1]} == {0x203}
    assert CobFunction.UNKNOWN not in frames


def test_trace_path_exists():
    assert Path(TRACES / 'SOURCES.md').is_file()

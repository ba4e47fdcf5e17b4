"""Frame codecs: hypothesis round trips over every field, length and range checks."""

import struct

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from spheroplat_ros.core.can import pdo
from spheroplat_ros.core.can.canopen_ids import NmtCommand, NmtState

u16 = st.integers(0, 0xFFFF)
i32 = st.integers(-(2**31), 2**31 - 1)
u8 = st.integers(0, 0xFF)


@given(u16, i32)
def test_rpdo1_round_trip(controlword, target):
    data = pdo.encode_rpdo1(controlword, target)
    assert len(data) == 6
    # Independent reference: the bytes a CAN analyser shows, little-endian.
    assert data == controlword.to_bytes(2, 'little') + target.to_bytes(4, 'little', signed=True)
    assert pdo.decode_rpdo1(data) == (controlword, target)
    # And through a python-can frame, as the bus carries it.
    msg = can.Message(arbitration_id=0x201, data=data, is_extended_id=False)
    assert pdo.decode_rpdo1(msg.data) == pdo.Rpdo1(controlword, target)


@given(u16, i32)
def test_tpdo1_round_trip(statusword, position):
    data = pdo.encode_tpdo1(statusword, position)
    assert data == statusword.to_bytes(2, 'little') + position.to_bytes(4, 'little', signed=True)
    decoded = pdo.decode_tpdo1(bytearray(data))
    assert (decoded.statusword, decoded.position_counts) == (statusword, position)


@pytest.mark.parametrize(
    ('controlword', 'target'),
    [(-1, 0), (0x10000, 0), (0, 2**31), (0, -(2**31) - 1), (True, 0), (0, 1.0)],
)
def test_rpdo1_range(controlword, target):
    with pytest.raises(pdo.FrameError):
        pdo.encode_rpdo1(controlword, target)
    with pytest.raises(ValueError):  # FrameError is a ValueError
        pdo.encode_tpdo1(controlword, target)


@given(st.binary(max_size=8).filter(lambda b: len(b) != 6))
def test_pdo_wrong_length(data):
    with pytest.raises(pdo.FrameError):
        pdo.decode_tpdo1(data)
    with pytest.raises(pdo.FrameError):
        pdo.decode_rpdo1(data)


@given(u16, u8, st.binary(max_size=5))
def test_emcy_round_trip(code, register, vendor):
    data = pdo.encode_emcy(code, register, vendor)
    assert len(data) == 8
    assert struct.unpack('<HB', data[:3]) == (code, register)
    emcy = pdo.decode_emcy(data)
    assert emcy == pdo.Emcy(code, register, vendor.ljust(5, b'\0'))
    assert isinstance(emcy.description, str) and emcy.description
    assert emcy.is_reset == (code < 0x100)


def test_emcy_checks():
    with pytest.raises(pdo.FrameError):
        pdo.encode_emcy(0x10000, 0)
    with pytest.raises(pdo.FrameError):
        pdo.encode_emcy(0x1000, 0x100)
    with pytest.raises(pdo.FrameError):
        pdo.encode_emcy(0x1000, 0, bytes(6))
    with pytest.raises(pdo.FrameError):
        pdo.decode_emcy(bytes(7))


@pytest.mark.parametrize(
    ('code', 'meaning'),
    [
        (0x8611, 'following error'),
        (0x8130, 'life guard error or heartbeat error'),
        (0x2310, 'continuous over current'),
        (0x0000, 'error reset or no error'),
        (0x2399, 'current, device output side (0x2399)'),
        (0x4123, 'temperature (0x4123)'),
        (0x8601, 'positioning controller (0x8601)'),
        (0xFF42, 'device specific (0xFF42)'),
    ],
)
def test_error_code_classes(code, meaning):
    assert pdo.describe_error_code(code) == meaning


@given(st.sampled_from(list(NmtState)), st.booleans())
def test_heartbeat_round_trip(state, toggle):
    data = pdo.encode_heartbeat(state)
    assert data == bytes([int(state)])
    assert pdo.decode_heartbeat(data) is state
    assert pdo.decode_heartbeat(bytes([data[0] | (0x80 if toggle else 0)])) is state


@pytest.mark.parametrize('data', [b'', b'\x05\x00', b'\x03'])
def test_heartbeat_bad(data):
    with pytest.raises(pdo.FrameError):
        pdo.decode_heartbeat(data)


@given(st.sampled_from(list(NmtCommand)), st.integers(0, 127))
def test_nmt_round_trip(command, node_id):
    data = pdo.encode_nmt(command, node_id)
    assert data == bytes([int(command), node_id])
    assert pdo.decode_nmt(data) == (command, node_id)


def test_nmt_bad():
    for data in (b'\x01', b'\x03\x01', b'\x01\x80', b'\x01\x01\x00'):
        with pytest.raises(pdo.FrameError):
            pdo.decode_nmt(data)
    with pytest.raises(pdo.FrameError):
        pdo.encode_nmt(NmtCommand.START, 128)


@given(st.none() | st.integers(1, 240))
def test_sync_round_trip(counter):
    assert pdo.decode_sync(pdo.encode_sync(counter)) == counter


def test_sync_bad():
    for counter in (0, 241):
        with pytest.raises(pdo.FrameError):
            pdo.encode_sync(counter)
    for data in (b'\x00', b'\x01\x02'):
        with pytest.raises(pdo.FrameError):
            pdo.decode_sync(data)

"""CAN log: record a virtual bus to candump text, replay it, get the same frames back."""

import itertools
import threading
import time

import can
import pytest

from spheroplat_ros.core.can.can_log import (
    CanLogRecorder,
    canplayer_command,
    log_channels,
    mix_foreign_traffic,
    read_can_log,
    replay,
    write_can_log,
)

from conftest import EXTDATA

HILCH = EXTDATA / 'canopen' / 'hilch_traces'
_channels = itertools.count()


def _channel() -> str:
    return f'test-can-log-{next(_channels)}'


def _frames() -> list[can.Message]:
    """Bursts of frames of every kind the platform and foreign nodes put on a bus."""
    frames = []
    for burst in range(4):
        frames += [
            can.Message(arbitration_id=0x080, data=b'', is_extended_id=False),
            can.Message(
                arbitration_id=0x181,
                data=bytes([0x27, 0x06, burst, 0, 0, 0]),
                is_extended_id=False,
            ),
            can.Message(arbitration_id=0x182, data=bytes(range(8)), is_extended_id=False),
            can.Message(arbitration_id=0x70A, is_remote_frame=True, dlc=1, is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDE0 + burst, data=b'\xff', is_extended_id=True),
        ]
    return frames


def _key(message: can.Message) -> tuple:
    return (
        message.arbitration_id,
        message.is_extended_id,
        message.is_remote_frame,
        b'' if message.is_remote_frame else bytes(message.data),
    )


def _record(tmp_path, gap_s: float = 0.15) -> tuple[list[can.Message], list[float]]:
    """Send bursts on a virtual bus while a recorder on its own bus writes can.log."""
    channel = _channel()
    sender = can.Bus(interface='virtual', channel=channel)
    listener = can.Bus(interface='virtual', channel=channel)
    recorder = CanLogRecorder(listener, tmp_path / 'can.log')
    sent, sent_at = _frames(), []
    try:
        for index, frame in enumerate(sent):
            if index and index % 5 == 0:
                time.sleep(gap_s)
            sent_at.append(time.time())
            sender.send(frame)
        deadline = time.monotonic() + 5.0
        while recorder.frames < len(sent) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        recorder.stop()
        listener.shutdown()
        sender.shutdown()
    return sent, sent_at


def test_the_recorder_writes_every_frame_in_order_as_candump_lines(tmp_path):
    sent, sent_at = _record(tmp_path)
    lines = (tmp_path / 'can.log').read_text().splitlines()
    assert len(lines) == len(sent)
    # candump -L: "(seconds) channel ID#DATA", what canplayer's sscanf reads.
    stamp, _channel_name, frame = lines[1].split()[:3]
    assert stamp.startswith('(') and stamp.endswith(')')
    assert frame == '181#270600000000'
    assert lines[3].split()[2] == '70A#R'
    assert lines[4].split()[2].startswith('01ABCDE0#')
    logged = read_can_log(tmp_path / 'can.log')
    assert [_key(m) for m in logged] == [_key(m) for m in sent]
    # Timestamps are the bus's own (Unix time), so gaps survive to the microsecond.
    for message, t in zip(logged, sent_at, strict=True):
        assert abs(message.timestamp - t) < 0.05


def test_replay_reproduces_ids_data_order_and_relative_timing(tmp_path):
    _record(tmp_path)
    logged = read_can_log(tmp_path / 'can.log')
    channel = _channel()
    player = can.Bus(interface='virtual', channel=channel)
    receiver = can.Bus(interface='virtual', channel=channel)
    received: list[can.Message] = []
    try:
        thread = threading.Thread(target=replay, args=(logged, player))
        thread.start()
        while len(received) < len(logged):
            message = receiver.recv(timeout=5.0)
            assert message is not None, f'only {len(received)} of {len(logged)} frames'
            received.append(message)
        thread.join()
    finally:
        player.shutdown()
        receiver.shutdown()
    assert [_key(m) for m in received] == [_key(m) for m in logged]
    recorded = [m.timestamp - logged[0].timestamp for m in logged]
    replayed = [m.timestamp - received[0].timestamp for m in received]
    for want, got in zip(recorded, replayed, strict=True):
        # Never early (MessageSync sleeps until each frame's time); late by little.
        assert want - 0.005 <= got <= want + 0.1, (want, got)


def test_replay_speed_scales_the_gaps(tmp_path):
    frames = [
        can.Message(
            timestamp=100.0 + 0.2 * i,
            arbitration_id=0x181,
            data=[i],
            is_extended_id=False,
            channel='vcan0',
        )
        for i in range(3)
    ]
    channel = _channel()
    player = can.Bus(interface='virtual', channel=channel)
    receiver = can.Bus(interface='virtual', channel=channel)
    try:
        stats = replay(frames, player, speed=4.0)
        got = [receiver.recv(timeout=1.0) for _ in frames]
    finally:
        player.shutdown()
        receiver.shutdown()
    assert stats.frames == 3
    assert stats.log_span_s == pytest.approx(0.4)
    assert got[2].timestamp - got[0].timestamp >= 0.1 - 0.005
    with pytest.raises(ValueError):
        replay(frames, player, speed=0.0)


def test_the_foreign_traces_parse_and_mix_into_the_platform_time_span(tmp_path):
    foreign = read_can_log(HILCH / 'ixxat1.log')
    assert len(foreign) == 781
    assert log_channels(foreign) == ['can0']
    platform = [
        can.Message(
            timestamp=1.7e9 + 0.01 * i,
            arbitration_id=0x181,
            data=i.to_bytes(2, 'little') + b'\x00' * 4,
            is_extended_id=False,
            channel='vcan0',
        )
        for i in range(1000)
    ]
    mixed = mix_foreign_traffic(platform, foreign)
    assert log_channels(mixed) == ['vcan0']
    stamps = [m.timestamp for m in mixed]
    assert stamps == sorted(stamps)
    assert stamps[0] == platform[0].timestamp and stamps[-1] <= platform[-1].timestamp
    ours = [m for m in mixed if m.channel == 'vcan0' and m in platform]
    assert [int.from_bytes(m.data[:2], 'little') for m in ours] == list(range(1000))
    assert len(mixed) > len(platform)
    # It writes back to a log canplayer can play on vcan0.
    assert write_can_log(tmp_path / 'mixed.log', mixed) == len(mixed)
    assert len(read_can_log(tmp_path / 'mixed.log')) == len(mixed)
    assert canplayer_command(tmp_path / 'mixed.log', 'vcan0', ['vcan0'])[-1] == 'vcan0=vcan0'

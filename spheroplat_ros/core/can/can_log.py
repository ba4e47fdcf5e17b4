"""Record a CAN bus to a candump log and put a log back on a bus.

The log is candump ``-L`` text, one frame a line: ``(1712345678.123456) vcan0 181#2700A08601``,
written by python-can's :class:`can.CanutilsLogWriter`, which adds a `` T``/`` R``
direction flag that both python-can's :class:`can.LogReader` and can-utils'
``canplayer`` accept (canplayer reads the first three fields only). Timestamps are the
bus's own: Unix time (s) for SocketCAN and for python-can's virtual bus.

Replay keeps each frame's id, data and order and the gaps between frames (scaled by
``speed``), through :class:`can.MessageSync`. On vcan0 the same log can also be played
with ``canplayer -I can.log vcan0=<channel in the log>`` (:func:`canplayer_command`).

>>> import can, tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / 'can.log'
>>> frames = [can.Message(timestamp=10.0 + i / 100, arbitration_id=0x181, data=[i],
...                       is_extended_id=False, channel='vcan0') for i in range(3)]
>>> write_can_log(path, frames)
3
>>> [m.data[0] for m in read_can_log(path)]
[0, 1, 2]
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

logger = logging.getLogger(__name__)


class CanLogRecorder:
    """Writes every frame a bus receives to a candump log, on a background thread.

    The recorder owns nothing but its notifier: the caller opens ``bus`` (one of its own,
    so that it receives every other participant's frames) and closes it after
    :meth:`stop`. ``frames`` counts what was written.
    """

    def __init__(self, bus: can.BusABC, path: str | Path) -> None:
        self.path = Path(path)
        self.frames = 0
        self._lock = threading.Lock()
        self._writer = can.CanutilsLogWriter(self.path)
        self._notifier: can.Notifier | None = can.Notifier(bus, [self._on_message], timeout=0.1)

    def _on_message(self, message: can.Message) -> None:
        if message.is_error_frame:
            return
        with self._lock:
            if self._writer is not None:
                self._writer.on_message_received(message)
                self.frames += 1

    def stop(self) -> None:
        """Stop listening and close the log (idempotent)."""
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None
        with self._lock:
            self._writer.stop()


def write_can_log(path: str | Path, messages: Iterable[can.Message]) -> int:
    """Write frames to a candump log; returns how many were written."""
    writer = can.CanutilsLogWriter(Path(path))
    count = 0
    try:
        for message in messages:
            writer.on_message_received(message)
            count += 1
    finally:
        writer.stop()
    return count


def read_can_log(path: str | Path) -> list[can.Message]:
    """Read every frame of a candump log (python-can's reader), in file order."""
    with can.LogReader(Path(path)) as reader:
        return list(reader)


def _copy(message: can.Message, **changes: Any) -> can.Message:
    fields: dict[str, Any] = {
        'timestamp': message.timestamp,
        'arbitration_id': message.arbitration_id,
        'is_extended_id': message.is_extended_id,
        'is_remote_frame': message.is_remote_frame,
        'is_error_frame': message.is_error_frame,
        'channel': message.channel,
        'dlc': message.dlc,
        'data': bytes(message.data),
        'is_fd': message.is_fd,
        'is_rx': message.is_rx,
        'bitrate_switch': message.bitrate_switch,
        'error_state_indicator': message.error_state_indicator,
    }
    fields.update(changes)
    return can.Message(**fields)


def on_channel(messages: Iterable[can.Message], channel: str) -> list[can.Message]:
    """Return the frames as logged on ``channel`` (a log renamed to another bus's name).

    >>> [m.channel for m in on_channel([can.Message(channel='vcan0')], 'can0')]
    ['can0']
    """
    return [_copy(message, channel=channel) for message in messages]


def frames_between(
    messages: Sequence[can.Message], start_s: float, end_s: float
) -> list[can.Message]:
    """Return the frames whose timestamp (s, the log's time base) is in [start_s, end_s]."""
    return [m for m in messages if start_s <= m.timestamp <= end_s]


def merge_logs(*logs: Sequence[can.Message]) -> list[can.Message]:
    """Merge frame sequences by timestamp; a stable sort keeps each log's own order."""
    merged = [m for log in logs for m in log]
    merged.sort(key=lambda m: m.timestamp)
    return merged


def mix_foreign_traffic(
    platform: Sequence[can.Message],
    foreign: Sequence[can.Message],
    channel: str | None = None,
    speedup: float = 1.0,
) -> list[can.Message]:
    """Return the platform's frames with foreign traffic laid over the same time span.

    ``foreign`` (e.g. another installation's trace, any time base) is shifted to start
    with the platform's first frame, its gaps divided by ``speedup`` (> 1 packs more of
    it into the span), cut at the platform's last frame, and given the platform's channel
    (or ``channel``); the merged list is in time order.
    """
    if not speedup > 0.0:
        raise ValueError(f'speedup must be positive, got {speedup!r}')
    if not platform:
        return list(foreign)
    first, last = platform[0].timestamp, platform[-1].timestamp
    target = channel or str(platform[0].channel)
    shifted = []
    if foreign:
        origin = foreign[0].timestamp
        for message in foreign:
            stamp = first + (message.timestamp - origin) / speedup
            if stamp > last:
                break
            shifted.append(_copy(message, timestamp=stamp, channel=target))
    return merge_logs(platform, shifted)


@dataclass(frozen=True)
class ReplayStats:
    """What a replay did: frames sent, the log's span and the replay's wall time (s)."""

    frames: int
    log_span_s: float
    wall_s: float


def time_scaled(messages: Iterable[can.Message], speed: float) -> Iterator[can.Message]:
    """Yield the frames with their gaps divided by ``speed`` (the first one's time kept)."""
    start: float | None = None
    for message in messages:
        if start is None:
            start = message.timestamp
        if speed == 1.0:
            yield message
        else:
            yield _copy(message, timestamp=start + (message.timestamp - start) / speed)


def replay(
    messages: Iterable[can.Message],
    bus: can.BusABC,
    *,
    speed: float = 1.0,
    stop: threading.Event | None = None,
    on_frame: Callable[[int, can.Message], None] | None = None,
) -> ReplayStats:
    """Send ``messages`` on ``bus`` at their recorded pace (``speed`` > 1: faster).

    Each frame keeps its id, data and flags; ``stop`` ends the replay early;
    ``on_frame(index, message)`` is called after each send (e.g. for progress). Long
    silences (over 60 s of log time) are skipped, as :class:`can.MessageSync` does.
    """
    if not speed > 0.0:
        raise ValueError(f'speed must be positive, got {speed!r}')
    count = 0
    first = last = None
    started = time.perf_counter()
    for message in can.MessageSync(time_scaled(messages, speed), timestamps=True):
        if stop is not None and stop.is_set():
            break
        outgoing = replace_channel(message, None)
        bus.send(outgoing)
        first = message.timestamp if first is None else first
        last = message.timestamp
        if on_frame is not None:
            on_frame(count, message)
        count += 1
    span = 0.0 if first is None or last is None else (last - first) * speed
    return ReplayStats(count, span, time.perf_counter() - started)


def replace_channel(message: can.Message, channel: str | None) -> can.Message:
    """Return a copy of ``message`` with another channel (None: the sending bus's own)."""
    return _copy(message, channel=channel, is_rx=False)


def log_channels(messages: Iterable[can.Message]) -> list[str]:
    """Return the channel names a log uses, in order of first appearance."""
    seen: dict[str, None] = {}
    for message in messages:
        seen.setdefault(str(message.channel), None)
    return list(seen)


def canplayer_command(
    log_path: str | Path, interface: str = 'vcan0', log_channels_: Sequence[str] = ('vcan0',)
) -> list[str]:
    """Return the can-utils ``canplayer`` command that plays ``log_path`` on ``interface``.

    Each channel named in the log is mapped to ``interface`` (``vcan0=can0``...).

    >>> canplayer_command('run/can.log', 'vcan0', ['can0'])
    ['canplayer', '-I', 'run/can.log', 'vcan0=can0']
    """
    return ['canplayer', '-I', str(log_path), *(f'{interface}={c}' for c in log_channels_)]

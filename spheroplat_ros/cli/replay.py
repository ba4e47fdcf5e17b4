"""``spheroplat replay RUN``: put a run's recorded CAN log back on a bus.

Frames keep their ids, data and order and the gaps between them (``--speed`` scales
the gaps). By default python-can plays the log (:class:`can.LogReader` +
:class:`can.MessageSync`) on SocketCAN ``vcan0``; ``--canplayer`` hands it to
can-utils' ``canplayer`` instead. ``--mix FILE`` lays another installation's traffic
(a candump log, e.g. ../shared/extdata/canopen/hilch_traces/pcan1.log) over the same
time span, to check that a listener ignores what it does not know.

Example, with the state node listening on vcan0::

    ros2 run spheroplat_ros state --ros-args --params-file runs/demo/params.yaml &
    spheroplat replay runs/demo --channel vcan0
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import can


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``spheroplat replay``."""
    parser.add_argument('run', type=Path, help='run folder (with can.log) or a candump log')
    parser.add_argument('--interface', default='socketcan',
                        help='python-can interface to play on (default socketcan)')
    parser.add_argument('--channel', default='vcan0', help='CAN channel (default vcan0)')
    parser.add_argument('--speed', type=float, default=1.0,
                        help='playback speed, 2 = twice as fast (default 1)')
    parser.add_argument('--mix', type=Path, action='append', default=[], metavar='FILE',
                        help='candump log of foreign traffic to mix in (repeatable)')
    parser.add_argument('--canplayer', action='store_true',
                        help="play with can-utils' canplayer (SocketCAN only)")


def log_path(target: Path) -> Path:
    """Return the candump log of a run folder, or ``target`` itself when it is a file."""
    from spheroplat_ros.core.run_folder import CAN_LOG_FILE

    return target / CAN_LOG_FILE if target.is_dir() else target


def prepare_messages(target: Path, mix: list[Path]) -> list[can.Message]:
    """Return the frames to play: the run's log with each ``mix`` log laid over its span."""
    from spheroplat_ros.core.can_log import mix_foreign_traffic, read_can_log

    messages = read_can_log(log_path(target))
    for foreign in mix:
        messages = mix_foreign_traffic(messages, read_can_log(foreign))
    return messages


def play_with_canplayer(messages: list[can.Message], channel: str) -> int:
    """Write ``messages`` to a temporary log and play it with canplayer on ``channel``."""
    from spheroplat_ros.core.can_log import canplayer_command, log_channels, write_can_log

    if shutil.which('canplayer') is None:
        print('spheroplat replay: canplayer not found (apt install can-utils)')
        return 1
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / 'replay.log'
        write_can_log(path, messages)
        command = canplayer_command(path, channel, log_channels(messages))
        print('running', ' '.join(command))
        return subprocess.run(command, check=False).returncode


def run(args: argparse.Namespace) -> int:
    """Replay the log; print what was sent."""
    import can

    from spheroplat_ros.cli.progress import ProgressLine
    from spheroplat_ros.core.can_log import replay
    from spheroplat_ros.core.run_folder import RunFolderError

    try:
        messages = prepare_messages(args.run, args.mix)
    except (OSError, ValueError, RunFolderError) as exc:
        print(f'spheroplat replay: cannot read the log: {exc}')
        return 1
    if not messages:
        print(f'spheroplat replay: {log_path(args.run)} holds no frames')
        return 1
    span = messages[-1].timestamp - messages[0].timestamp
    print(f'replaying {len(messages)} frames ({span:.1f} s of log) on '
          f'{args.interface} {args.channel} at speed {args.speed:g}')
    if args.canplayer:
        return play_with_canplayer(messages, args.channel)
    try:
        bus = can.Bus(interface=args.interface, channel=args.channel)
    except (OSError, can.CanError, ValueError) as exc:
        print(f'spheroplat replay: cannot open {args.interface} {args.channel}: {exc}')
        return 1
    bar = ProgressLine('replay', len(messages))
    first = messages[0].timestamp
    try:
        stats = replay(messages, bus, speed=args.speed,
                       on_frame=lambda i, m: bar.update(i + 1, f'{m.timestamp - first:7.2f} s'))
    except KeyboardInterrupt:
        print()
        return 130
    finally:
        bus.shutdown()
    bar.close(f'{stats.frames} frames in {stats.wall_s:.1f} s')
    return 0

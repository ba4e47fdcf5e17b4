"""``spheroplat replay RUN``: put a run's recorded CAN log back on a bus.

Frames keep their ids, data and order and the gaps between them (``--speed`` scales
the gaps). By default python-can plays the log (:class:`can.LogReader` +
:class:`can.MessageSync`) on SocketCAN ``vcan0``; ``--canplayer`` hands it to
can-utils' ``canplayer`` instead. ``--mix FILE`` lays another installation's traffic
(a candump log, e.g. ../shared/extdata/canopen/hilch_traces/pcan1.log) over the same
time span, to check that a listener ignores what it does not know.

``--check`` runs a state node in this process on the bus, plays the log to it and
compares the joint states it publishes with the run's ``joint_states.csv``, to the
encoders' resolution (:mod:`spheroplat_ros.core.runs.replay_check`); what it published goes
to ``RUN/replay_check/``. The node publishes every drive cycle it receives, so the log
plays at its recorded pace unless ``--speed`` says otherwise. ``--start``/``--duration``
replay a window of the run (s since its start).

Examples::

    ros2 run spheroplat_ros state --ros-args --params-file runs/demo/params.yaml &
    spheroplat replay runs/demo --channel vcan0
    spheroplat replay runs/demo --check --start 42 --duration 4
"""

from __future__ import annotations

import argparse
import math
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
    parser.add_argument(
        '--interface',
        default='socketcan',
        help='python-can interface to play on (default socketcan)',
    )
    parser.add_argument('--channel', default='vcan0', help='CAN channel (default vcan0)')
    parser.add_argument(
        '--speed',
        type=_positive_speed,
        default=1.0,
        help='playback speed, 2 = twice as fast (default 1)',
    )
    parser.add_argument(
        '--start',
        type=float,
        default=None,
        metavar='S',
        help='replay from S s after the run started (default: from its start)',
    )
    parser.add_argument(
        '--duration',
        type=float,
        default=None,
        metavar='S',
        help='replay S s of the run (default: to its end)',
    )
    parser.add_argument(
        '--mix',
        type=Path,
        action='append',
        default=[],
        metavar='FILE',
        help='candump log of foreign traffic to mix in (repeatable)',
    )
    parser.add_argument(
        '--mix-speedup',
        type=float,
        default=1.0,
        metavar='K',
        help='pack the foreign traffic K times denser (default 1)',
    )
    parser.add_argument(
        '--canplayer', action='store_true', help="play with can-utils' canplayer (SocketCAN only)"
    )
    parser.add_argument(
        '--check',
        action='store_true',
        help='replay to a state node here and compare with joint_states.csv'
        ' (--interface virtual where there is no vcan0)',
    )


def log_path(target: Path) -> Path:
    """Return the candump log of a run folder, or ``target`` itself when it is a file."""
    from spheroplat_ros.core.runs.run_folder import CAN_LOG_FILE

    return target / CAN_LOG_FILE if target.is_dir() else target


def run_start_s(target: Path, messages: list[can.Message]) -> float:
    """Return the run's start (Unix time, s): run.json's, else the log's first frame."""
    from spheroplat_ros.core.runs.run_folder import RunFolder, RunFolderError

    if target.is_dir():
        try:
            return RunFolder(target, create=False).read_manifest().start_time_unix_s
        except RunFolderError:
            pass
    return messages[0].timestamp if messages else 0.0


def prepare_messages(
    target: Path,
    mix: list[Path],
    start_s: float | None = None,
    duration_s: float | None = None,
    mix_speedup: float = 1.0,
) -> list[can.Message]:
    """Return the frames to play: the run's log (a window of it), ``mix`` logs laid over."""
    from spheroplat_ros.core.can.can_log import frames_between, mix_foreign_traffic, read_can_log

    messages = read_can_log(log_path(target))
    if messages and (start_s is not None or duration_s is not None):
        origin = run_start_s(target, messages) + (start_s or 0.0)
        end = origin + duration_s if duration_s is not None else float('inf')
        messages = frames_between(messages, origin, end)
    for foreign in mix:
        messages = mix_foreign_traffic(messages, read_can_log(foreign), speedup=mix_speedup)
    return messages


def check(target: Path, messages: list[can.Message], args: argparse.Namespace) -> int:
    """Replay to a state node in this process; compare with the run's joint states."""
    from spheroplat_ros.cli.progress import ProgressLine
    from spheroplat_ros.core.runs.replay_check import (
        encoder_tolerances,
        joint_state_agreement,
        log_positions,
        positions_from_log,
    )
    from spheroplat_ros.core.runs.run_folder import PARAMS_FILE, RunFolder
    from spheroplat_ros.nodes.state_replay import replay_into_state_node

    if not target.is_dir():
        print('spheroplat replay: --check needs a run folder (with joint_states.csv)')
        return 1

    from spheroplat_ros.core.can.can_bus import open_bus

    folder = RunFolder(target, create=False)
    params = folder.read_parameters()
    speed = args.speed
    bar = ProgressLine('replay', len(messages))
    replayed, stats = replay_into_state_node(
        messages,
        lambda: open_bus(args.interface, args.channel),
        folder.file('replay_check'),
        params,
        params_file=folder.file(PARAMS_FILE),
        speed=speed,
        on_frame=lambda i, _m: bar.update(i + 1, f'frame {i + 1}'),
    )
    bar.close(f'{stats.frames} frames in {stats.wall_s:.1f} s')
    start = run_start_s(target, messages)
    first, last = messages[0].timestamp - start, messages[-1].timestamp - start
    # Joint states in the first cycles of a window may come from TPDO1s before it.
    recorded = folder.read_table('joint_states').between(first + 0.05, last)
    table = replayed.read_table('joint_states')
    from_log = positions_from_log(
        table, log_positions(messages, params), encoder_tolerances(params)
    )
    for item in from_log.values():
        print(
            ('ok     ' if item.ok() else 'DIFFER ') + 'published positions that a TPDO1 '
            f'carried: {item.describe()}'
        )
    agreement = joint_state_agreement(recorded, table, encoder_tolerances(params))
    for item in agreement.values():
        print(
            ('ok     ' if item.ok() else 'DIFFER ')
            + 'recorded positions reproduced: '
            + item.describe()
        )
    good = all(item.ok() for item in agreement.values()) and all(
        item.ok() for item in from_log.values()
    )
    print(
        f'replay {"reproduces" if good else "does NOT reproduce"} the recorded joint states '
        f'({len(recorded)} rows, {first:.2f}-{last:.2f} s); replayed in {replayed.path}'
    )
    return 0 if good else 1


def _positive_speed(text: str) -> float:
    """Parse ``--speed``: a finite factor above 0, else an argparse error."""
    try:
        speed = float(text)
    except ValueError:
        speed = math.nan
    if not (math.isfinite(speed) and speed > 0.0):
        raise argparse.ArgumentTypeError(f'must be a finite number above 0, got {text!r}')
    return speed


def play_with_canplayer(messages: list[can.Message], channel: str, speed: float = 1.0) -> int:
    """Write ``messages`` (gaps / ``speed``) to a temporary log; canplayer plays it."""
    from spheroplat_ros.core.can.can_log import (
        canplayer_command,
        log_channels,
        time_scaled,
        write_can_log,
    )

    if shutil.which('canplayer') is None:
        print('spheroplat replay: canplayer not found (apt install can-utils)')
        return 1
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / 'replay.log'
        write_can_log(path, time_scaled(messages, speed))
        command = canplayer_command(path, channel, log_channels(messages))
        print('running', ' '.join(command))
        return subprocess.run(command, check=False).returncode


def run(args: argparse.Namespace) -> int:
    """Replay the log; print what was sent."""
    import can

    from spheroplat_ros.cli.progress import ProgressLine
    from spheroplat_ros.core.can.can_bus import open_bus
    from spheroplat_ros.core.can.can_log import replay
    from spheroplat_ros.core.runs.run_folder import RunFolderError

    try:
        messages = prepare_messages(
            args.run, args.mix, args.start, args.duration, args.mix_speedup
        )
    except (OSError, ValueError, RunFolderError) as exc:
        print(f'spheroplat replay: cannot read the log: {exc}')
        return 1
    if not messages:
        print(f'spheroplat replay: {log_path(args.run)} holds no frames')
        return 1
    span = messages[-1].timestamp - messages[0].timestamp
    print(
        f'replaying {len(messages)} frames ({span:.1f} s of log) on '
        f'{args.interface} {args.channel}'
    )
    if args.check:
        return check(args.run, messages, args)
    if args.canplayer:
        return play_with_canplayer(messages, args.channel, args.speed)
    try:
        bus = open_bus(args.interface, args.channel)
    except (OSError, can.CanError, ValueError) as exc:
        print(f'spheroplat replay: cannot open {args.interface} {args.channel}: {exc}')
        return 1
    bar = ProgressLine('replay', len(messages))
    first = messages[0].timestamp
    try:
        stats = replay(
            messages,
            bus,
            speed=args.speed,
            on_frame=lambda i, m: bar.update(i + 1, f'{m.timestamp - first:7.2f} s'),
        )
    except KeyboardInterrupt:
        print()
        return 130
    finally:
        bus.shutdown()
    bar.close(f'{stats.frames} frames in {stats.wall_s:.1f} s')
    return 0

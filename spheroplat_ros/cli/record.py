"""``spheroplat record``: record the CAN bus and the ROS side of a run into a run folder.

Run it beside a running platform (``ros2 launch spheroplat_ros sim.launch.py`` on vcan0,
or the real one on can0): it writes ``can.log`` from its own socket on the bus, every
topic of the chain to ``recording.mcap`` (ROS 2 CDR, for Foxglove, PlotJuggler and
``ros2 bag``), the vehicle input, setpoints, joint states and head pose to CSVs, the
parameters to ``params.yaml`` and a ``run.json`` manifest, until --duration has passed
or Ctrl-C.

Example::

    spheroplat record --out runs/drive1 --channel vcan0 --duration 60
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``spheroplat record``."""
    parser.add_argument('--out', type=Path, required=True, help='run folder to write')
    parser.add_argument(
        '--params',
        type=Path,
        default=None,
        help='parameters file of the platform (default: the shipped one)',
    )
    parser.add_argument(
        '--interface',
        default=None,
        help='python-can interface (default: can.interface of the params)',
    )
    parser.add_argument(
        '--channel', default=None, help='CAN channel (default: can.channel of the params, vcan0)'
    )
    parser.add_argument('--no-can', action='store_true', help='record the ROS side only')
    parser.add_argument(
        '--duration',
        type=float,
        default=None,
        metavar='S',
        help='stop after S seconds (default: at Ctrl-C)',
    )
    parser.add_argument(
        '--start-time',
        type=float,
        default=None,
        metavar='UNIX_S',
        help="the run's start (Unix time, s) the CSVs' times count from "
        '(default: now; spheroplat demo passes its own)',
    )


#: s: longest a stopped recorder goes on taking the messages already queued for it.
DRAIN_LIMIT_S = 30.0
#: s: this long without a message, the queues are empty.
_DRAIN_IDLE_S = 0.2
#: s between two passes of the recorder over its subscriptions' queues. Each queue
#: holds ``recorder_node._DEPTH`` messages (80 s of a 250 Hz topic); a pass every 10 ms
#: takes about 3 of each of the chain's 250 Hz topics.
POLL_PERIOD_S = 0.01


def drain(node: Any, limit_s: float) -> int:
    """Take queued messages until none is left (or ``limit_s`` s); return how many.

    The recorder's subscriptions queue up to 20 000 messages each. Beside a busy loop
    it fell up to 20 s behind the chain, and a stop that closed the tables at once lost
    that backlog, messages DDS had already delivered (seen: setpoint.csv ending 13 s
    before the drive did). Drained, 4 000 to 7 000 more messages were recorded.
    """
    count = 0
    now = time.monotonic()
    end, idle_since = now + limit_s, now
    while now < end and now - idle_since < _DRAIN_IDLE_S:
        taken = node.take_queued()
        now = time.monotonic()
        if taken:
            count, idle_since = count + taken, now
        else:
            time.sleep(POLL_PERIOD_S)
    return count


def bus_kind(interface: str, channel: str) -> str:
    """Return the manifest's bus type: the channel for SocketCAN (vcan0), else the interface."""
    return channel if interface == 'socketcan' else interface


#: The signals that stop a recording cleanly (Ctrl-C; a launcher's or the demo's stop).
def spin_recorder(
    params: dict[str, Any],
    folder: Any,
    bus: Any,
    bus_info: Any,
    duration_s: float | None,
    command: str,
    start_time_unix_s: float | None = None,
) -> dict[str, int]:
    """Spin a recorder node until ``duration_s`` (s) or Ctrl-C; write the manifest."""
    import sys

    import rclpy

    from spheroplat_ros.cli.progress import ProgressLine
    from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
    from spheroplat_ros.core.realtime import favour_current_thread
    from spheroplat_ros.core.runs.run_folder import RunManifest
    from spheroplat_ros.nodes.recorder_node import (
        DIAGNOSTICS_PERIOD_S,
        RECORDED_TOPICS,
        RecorderNode,
    )
    from spheroplat_ros.nodes.shutdown import StopFlag

    kinematics = PlatformKinematics(LinkageGeometry.from_parameters(params))
    start = time.time() if start_time_unix_s is None else start_time_unix_s
    # Before rclpy.init, so that Fast DDS's receive threads inherit it too: at nice 0,
    # beside a busy loop, the recorder fell behind the chain's 2.5 k messages and frames
    # a second and lost a third of the setpoints (core.realtime.OBSERVER_NICENESS).
    if int(params.get('rt.priority', 0)):
        print(f'record: {favour_current_thread()}', file=sys.stderr, flush=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = RecorderNode(
        folder, start, kinematics.neutral_head_position().tolist(), bus, context=context
    )
    bar = ProgressLine('record', duration_s or 1.0)
    # rclpy installs no signal handler for a context of our own, and a process started
    # in the background of a script inherits SIGINT ignored: without a handler, the
    # demo's SIGINT went unheard, the recorder was killed and its tables never closed.
    # A flag, not a KeyboardInterrupt: see StopFlag. No executor: the node's queues are
    # taken in passes (RecorderNode.take_queued), its diagnostics published from here.
    next_report = time.monotonic()
    with StopFlag() as stop:
        try:
            while (
                not stop
                and context.ok()
                and (duration_s is None or time.time() - start < duration_s)
            ):
                node.take_queued()
                if time.monotonic() >= next_report:
                    next_report += DIAGNOSTICS_PERIOD_S
                    node.publish_diagnostics()
                    bar.update(
                        min(time.time() - start, duration_s or 0.0),
                        f'{time.time() - start:6.1f} s  '
                        + '  '.join(f'{k} {v}' for k, v in node.rows.items()),
                    )
                time.sleep(POLL_PERIOD_S)
            if context.ok():
                drained = drain(node, DRAIN_LIMIT_S)
                print(f'record: {drained} queued messages recorded', file=sys.stderr, flush=True)
        finally:
            # Each step said, so that a log shows where a stop got stuck (a run folder
            # without run.json means the recorder was killed before the end).
            print(
                'record: stopping, closing the tables, recording.mcap and can.log',
                file=sys.stderr,
                flush=True,
            )
            node.close()
            counts = node.rows
            mcap_messages = node.mcap_messages
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            print('record: tables closed', file=sys.stderr, flush=True)
    bar.close(f'{time.time() - start:.1f} s recorded')
    folder.write_manifest(
        RunManifest(
            name=folder.name,
            command=command,
            start_time_unix_s=start,
            bus=bus_info,
            input={'kind': 'ros', 'topics': [spec.topic for spec in RECORDED_TOPICS]},
            durations_s={'recorded': time.time() - start},
            counts=counts,
            extra={'mcap_messages': mcap_messages},
        )
    )
    return counts


def run(args: argparse.Namespace) -> int:
    """Record until the duration or Ctrl-C; print where the run folder is."""
    import sys

    import can

    from spheroplat_ros.core.can.can_bus import (
        RECORDER_RECEIVE_BUFFER_BYTES,
        enlarge_receive_buffer,
        open_bus,
    )
    from spheroplat_ros.core.config import load_parameters, use_loopback_dds
    from spheroplat_ros.core.runs.run_folder import BusInfo, RunFolder

    use_loopback_dds()
    params = load_parameters(args.params)
    folder = RunFolder(args.out)
    folder.write_parameters(params)
    interface = args.interface or str(params.get('can.interface', 'socketcan'))
    channel = args.channel or str(params.get('can.channel', 'vcan0'))
    bus = None
    if not args.no_can:
        try:
            bus = open_bus(interface, channel)
        except (OSError, can.CanError, ValueError) as exc:
            print(
                f'spheroplat record: cannot open CAN {interface} {channel}: {exc} '
                '(--no-can records the ROS side only)'
            )
            return 1
        buffer = enlarge_receive_buffer(bus, RECORDER_RECEIVE_BUFFER_BYTES)
        print(
            f'recording CAN bus {interface} {channel} to {folder.can_log} '
            f'(receive buffer {buffer} bytes)'
        )
    info = BusInfo(bus_kind(interface, channel), interface, channel) if bus else None
    try:
        counts = spin_recorder(
            params, folder, bus, info, args.duration, ' '.join(sys.argv), args.start_time
        )
    finally:
        if bus is not None:
            bus.shutdown()
    print(f'run folder: {folder.path} ({", ".join(f"{k} {v}" for k, v in counts.items())})')
    return 0

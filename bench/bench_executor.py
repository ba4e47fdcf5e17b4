"""Executor benchmark: the driver node on rclpy's MultiThreadedExecutor and on ours, side by side.

Each row runs the shipped DriverNode on a 4-thread executor with a monitor node beside it
(a diagnostics subscription, as the in-process tests and the one-process demo have), the
simulated drives on python-can's virtual bus, SYNC from the node's cycle thread (before
the cycle left the executor: from its control timer, as in docs/driver.md's table), and
``platform/setpoint`` streamed every ``--setpoint-period`` s from the main thread. Per row:

* setpoints sent (the main thread's own pace: it starves when the spin thread holds the
  GIL) and received by the driver, and the longest gap between two received ones;
* control cycles run against those due, and the longest gap between two;
* setpoint-watchdog trips (``driver.setpoint_timeout`` 0.1 s: each one ramps the platform
  towards neutral while the stream is still running);
* the process's CPU, in cores.

Rows: ``rclpy MultiThreadedExecutor`` and ``QueueOnceMultiThreadedExecutor``
(spheroplat_ros/nodes/executor.py), at each ``--cycles`` period. Python timing on a
shared host: compare rows of one run, not runs.

    .venv/bin/python bench/bench_executor.py           # prints a table, writes JSON
    .venv/bin/python bench/bench_executor.py --tiny    # a smoke run (the test suite's)
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from bench_driver import drives_on, relaxed_params  # noqa: E402

from spheroplat_ros.core.config import use_loopback_dds  # noqa: E402
from spheroplat_ros.nodes.driver_node import DriverNode  # noqa: E402
from spheroplat_ros.nodes.executor import (  # noqa: E402
    ExecutorThread,
    QueueOnceMultiThreadedExecutor,
)

EXECUTORS = {
    'rclpy MultiThreadedExecutor': MultiThreadedExecutor,
    'QueueOnceMultiThreadedExecutor': QueueOnceMultiThreadedExecutor,
}
_channels = itertools.count()


@dataclass
class Row:
    name: str
    cycle_ms: float
    seconds: float
    setpoints_sent: int
    setpoints_received: int
    max_setpoint_gap_ms: float
    cycles_run: int
    cycles_due: int
    max_cycle_gap_ms: float
    watchdog_trips: int
    cpu_cores: float


class _WatchdogTrips(logging.Handler):
    """Counts the master's 'no setpoint' warnings: each is a ramp towards neutral."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.trips = 0

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage().startswith('no setpoint for'):
            self.trips += 1


def _max_gap_ms(stamps: list[float]) -> float:
    return max((1e3 * (b - a) for a, b in itertools.pairwise(stamps)), default=float('inf'))


def row(
    context: Context, name: str, cycle_s: float, seconds: float, setpoint_period_s: float
) -> Row:
    channel = f'bench-executor-{next(_channels)}'
    params = relaxed_params(channel, cycle_s)
    overrides = {
        k: params[k]
        for k in (
            'can.interface',
            'can.channel',
            'can.cycle_period',
            'can.tpdo_missing_cycles',
            'can.master_heartbeat_period',
            'can.drive_heartbeat_period',
            'drives.yaw.following_error_window',
            'drives.crank.following_error_window',
        )
    }
    overrides['driver.use_bcm_sync'] = False
    trips = _WatchdogTrips()
    logging.getLogger('spheroplat_ros.core.driver.drive_master').addHandler(trips)
    with drives_on(channel, params):
        bus = can.Bus(interface='virtual', channel=channel)
        node = DriverNode(
            bus=bus,
            context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )
        monitor = rclpy.create_node('bench_monitor', context=context)
        monitor.create_subscription(DiagnosticArray, '/diagnostics', lambda _msg: None, 10)
        publisher = monitor.create_publisher(JointState, 'platform/setpoint', 10)
        executor = EXECUTORS[name](num_threads=4, context=context)
        executor.add_node(node)
        executor.add_node(monitor)
        spinner = ExecutorThread(executor).start()
        try:
            node.trigger_configure()
            node.trigger_activate()
            master = node.master
            assert master is not None and master.phase.value == 'enabled', 'not enabled'
            received: list[float] = []
            cycles: list[float] = []
            set_setpoint, cycle = master.set_setpoint, master.cycle

            def counted_setpoint(setpoint: Any) -> None:
                received.append(time.monotonic())
                set_setpoint(setpoint)

            def counted_cycle(*args: Any, **kwargs: Any) -> None:
                cycles.append(time.monotonic())
                cycle(*args, **kwargs)

            master.set_setpoint, master.cycle = counted_setpoint, counted_cycle
            trips.trips, sent = 0, 0
            cpu0, start = time.process_time(), time.monotonic()
            while time.monotonic() - start < seconds:
                publisher.publish(JointState(name=['yaw', 'crank'], position=[0.0, 0.0]))
                sent += 1
                time.sleep(setpoint_period_s)
            wall = time.monotonic() - start
            cpu = (time.process_time() - cpu0) / wall
            master.set_setpoint, master.cycle = set_setpoint, cycle
            result = Row(
                name,
                1e3 * cycle_s,
                wall,
                sent,
                len(received),
                _max_gap_ms(received),
                len(cycles),
                round(wall / cycle_s),
                _max_gap_ms(cycles),
                trips.trips,
                cpu,
            )
            node.trigger_deactivate()
            node.trigger_cleanup()
        finally:
            logging.getLogger('spheroplat_ros.core.driver.drive_master').removeHandler(trips)
            spinner.stop()
            node.destroy_node()
            monitor.destroy_node()
            bus.shutdown()
    return result


def table(rows: list[Row]) -> str:
    lines = [
        '| executor | cycle | setpoints sent / received | max setpoint gap | cycles run / '
        'due | max cycle gap | watchdog trips | CPU (cores) |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        lines.append(
            f'| {r.name} | {r.cycle_ms:g} ms | {r.setpoints_sent} / {r.setpoints_received} | '
            f'{r.max_setpoint_gap_ms:.0f} ms | {r.cycles_run} / {r.cycles_due} | '
            f'{r.max_cycle_gap_ms:.0f} ms | {r.watchdog_trips} | {r.cpu_cores:.2f} |'
        )
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--tiny', action='store_true', help='a smoke run: short rows')
    parser.add_argument('--seconds', type=float, default=5.0, help='s of streaming per row')
    parser.add_argument(
        '--cycles', type=float, nargs='+', default=[0.02, 0.004], help='control cycle periods (s)'
    )
    parser.add_argument(
        '--setpoint-period', type=float, default=0.01, help='s between two published setpoints'
    )
    parser.add_argument(
        '--out', type=Path, default=REPO / 'build' / 'bench' / 'bench_executor.json'
    )
    args = parser.parse_args(argv)
    if args.tiny:
        args.seconds, args.cycles = 0.5, [0.02]
    use_loopback_dds()
    context = Context()
    rclpy.init(context=context)
    rows: list[Row] = []
    try:
        for cycle_s in args.cycles:
            for name in EXECUTORS:
                rows.append(row(context, name, cycle_s, args.seconds, args.setpoint_period))
                print(f'{name} @ {1e3 * cycle_s:g} ms: done', file=sys.stderr, flush=True)
    finally:
        rclpy.try_shutdown(context=context)
    print(table(rows))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                'host': os.uname().nodename,
                'cpus': os.cpu_count(),
                'load_avg': os.getloadavg(),
                'setpoint_period_s': args.setpoint_period,
                'rows': [r.__dict__ for r in rows],
            },
            indent=2,
        )
    )
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

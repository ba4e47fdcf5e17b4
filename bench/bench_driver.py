"""Driver benchmark: setpoint -> RPDO latency and cycle jitter, side by side, one run.

On the host (python-can's virtual bus, the simulated drives in-process), at 250 Hz and
1 kHz, each row drives the same two simulated drives:

* ``driver node (MT, Python SYNC)``: the shipped DriverNode on its multi-threaded
  executor (``QueueOnceMultiThreadedExecutor``, see bench_executor.py), SYNC sent by its
  cycle thread (CycleRunner);
* ``driver node (MT, periodic SYNC)``: the same with ``driver.use_bcm_sync``: SYNC from a
  periodic task (python-can's thread on the virtual bus; the kernel's BCM on socketcan),
  the cycle run on each SYNC seen by the receive thread;
* ``control timer, SingleThreadedExecutor`` / ``control timer, EventsExecutor``: the same
  master cycle called from a plain rclpy timer, on rclpy's default executor and on
  ``rclpy.experimental.EventsExecutor`` (the driver node needs a multi-threaded executor
  for its blocking transitions, so the master is enabled beforehand here);
* ``CycleRunner thread``: the core's own thread, no ROS in the cycle;
* ``canopen sync.start + rpdo.start``: the canopen package's machinery: its SYNC
  producer (``network.sync.start(period)``) and the RPDO1 maps' periodic transmission
  (``node.rpdo[1].start(period)``), the setpoint written into the map (``.raw``, then
  ``.update()``) by a subscription. It has no per-cycle hook, so no limiter runs.

Per row: the SYNC period's jitter (mean, stdev, p99 and max |period - cycle|), RPDO1s per
SYNC, and the latency from publishing a ``platform/setpoint`` to the first RPDO1 frame on
the bus that carries its effect (a small step from rest; timestamps of the virtual bus).
Python timing on a shared, loaded host: compare rows of one run, not runs.

    .venv/bin/python bench/bench_driver.py            # prints a table, writes JSON
    .venv/bin/python bench/bench_driver.py --tiny     # a smoke run (the test suite's)
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import canopen
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from spheroplat_ros.core.can.pdo import decode_rpdo1  # noqa: E402
from spheroplat_ros.core.config import load_parameters, use_loopback_dds  # noqa: E402
from spheroplat_ros.core.driver.config import MasterConfig  # noqa: E402
from spheroplat_ros.core.driver.drive_master import CycleRunner, DriveMaster  # noqa: E402
from spheroplat_ros.core.driver.setpoints import parse_setpoint  # noqa: E402
from spheroplat_ros.core.sim.drive import SimDriveConfig  # noqa: E402
from spheroplat_ros.core.sim.drives import SimulatedDrives  # noqa: E402
from spheroplat_ros.core.sim.objects import drive_object_dictionary  # noqa: E402
from spheroplat_ros.nodes.driver_node import DriverNode  # noqa: E402
from spheroplat_ros.nodes.executor import (  # noqa: E402
    ExecutorThread,
    QueueOnceMultiThreadedExecutor,
)

_channels = itertools.count()
STEP = 0.002  # rad: the setpoint step whose RPDO1 the latency waits for
YAW_RPDO = 0x201


def relaxed_params(channel: str, period: float) -> dict[str, Any]:
    """platform.yaml on the virtual bus; supervision times a loaded host keeps."""
    params = load_parameters()
    params.update(
        {
            'can.interface': 'virtual',
            'can.channel': channel,
            'can.cycle_period': period,
            'can.tpdo_missing_cycles': 100,
            'can.master_heartbeat_period': 0.3,
            'can.drive_heartbeat_period': 0.3,
            'drives.yaw.following_error_window': 2_000_000,
            'drives.crank.following_error_window': 4_000_000,
            'driver.use_bcm_sync': False,
        }
    )
    return params


class Spy(can.Listener):
    """Every SYNC and yaw RPDO1 on the channel, with the virtual bus's timestamps."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface='virtual', channel=channel)
        self.syncs: list[float] = []
        self.rpdos: list[tuple[float, int]] = []
        self._notifier = can.Notifier(self.bus, [self], timeout=0.05)

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == 0x080:
            self.syncs.append(msg.timestamp)
        elif msg.arbitration_id == YAW_RPDO:
            self.rpdos.append((msg.timestamp, decode_rpdo1(msg.data).target_counts))

    def close(self) -> None:
        self._notifier.stop()
        self.bus.shutdown()


@dataclass
class Row:
    name: str
    rate_hz: float
    sync: dict[str, float]
    rpdo_per_sync: float
    latency_ms: dict[str, float]


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {'n': 0}
    ordered = sorted(values)
    return {
        'n': len(values),
        'mean': statistics.fmean(values),
        'stdev': statistics.pstdev(values),
        'p50': statistics.median(values),
        'p99': ordered[int(0.99 * (len(ordered) - 1))],
        'max': ordered[-1],
    }


def sync_jitter(stamps: list[float], period: float) -> dict[str, float]:
    periods = [1e3 * (b - a) for a, b in itertools.pairwise(stamps)]
    jitter = [abs(p - 1e3 * period) for p in periods]
    out = {'syncs': float(len(stamps))}
    if periods:
        out.update(
            {
                'mean_period_ms': statistics.fmean(periods),
                'stdev_ms': statistics.pstdev(periods),
                'p99_abs_jitter_ms': sorted(jitter)[int(0.99 * (len(jitter) - 1))],
                'max_abs_jitter_ms': max(jitter),
            }
        )
    return out


def measure(
    spy: Spy, publish: Callable[[float], None], period: float, seconds: float, samples: int
) -> tuple[dict[str, float], float, dict[str, float]]:
    """Jitter over ``seconds`` of steady cycling, then ``samples`` setpoint steps."""
    publish(0.0)
    time.sleep(0.3)
    first_sync, first_rpdo = len(spy.syncs), len(spy.rpdos)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        publish(0.0)
        time.sleep(0.02)
    syncs = spy.syncs[first_sync:]
    per_sync = (len(spy.rpdos) - first_rpdo) / max(1, len(syncs))
    latencies = []
    target = 0.0
    for k in range(samples):
        settle_end = time.monotonic() + 0.15
        while time.monotonic() < settle_end:  # keep it fresh, let it come to rest
            publish(target)
            time.sleep(0.02)
        before = spy.rpdos[-1][1] if spy.rpdos else None
        mark = len(spy.rpdos)
        target = STEP * (1 + k % 2)
        sent = time.time()
        publish(target)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            changed = [t for t, counts in spy.rpdos[mark:] if counts != before and t >= sent]
            if changed:
                latencies.append(1e3 * (changed[0] - sent))
                break
            time.sleep(0.0005)
        publish(target)
    return sync_jitter(syncs, period), per_sync, _stats(latencies)


@contextmanager
def drives_on(channel: str, params: dict[str, Any]) -> Iterator[SimulatedDrives]:
    bus = can.Bus(interface='virtual', channel=channel)
    drives = SimulatedDrives.from_parameters(bus, params)
    drives.start()
    try:
        yield drives
    finally:
        drives.close()
        bus.shutdown()


@contextmanager
def spinning(executor: Any) -> Iterator[None]:
    spinner = ExecutorThread(executor).start()
    try:
        yield
    finally:
        spinner.stop()


def setpoint_publisher(context: Context) -> tuple[Node, Callable[[float], None]]:
    """A node of its own publishing platform/setpoint; ``publish(yaw)`` (crank at 0)."""
    node = rclpy.create_node('bench_publisher', context=context)
    pub = node.create_publisher(JointState, 'platform/setpoint', 10)
    return node, lambda yaw: pub.publish(JointState(name=['yaw', 'crank'], position=[yaw, 0.0]))


def row_driver_node(
    context: Context, period: float, periodic_sync: bool, seconds: float, samples: int
) -> Row:
    channel = f'bench-{next(_channels)}'
    params = relaxed_params(channel, period)
    with drives_on(channel, params):
        spy = Spy(channel)
        bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=periodic_sync)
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
        overrides['driver.use_bcm_sync'] = periodic_sync
        node = DriverNode(
            bus=bus,
            context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )
        publisher_node, publish = setpoint_publisher(context)
        executor = QueueOnceMultiThreadedExecutor(num_threads=4, context=context)
        executor.add_node(node)
        try:
            with spinning(executor):
                node.trigger_configure()
                node.trigger_activate()
                assert node.master is not None and node.master.phase.value == 'enabled', (
                    node.master.status() if node.master else 'no master'
                )
                jitter, per_sync, latency = measure(spy, publish, period, seconds, samples)
                node.trigger_deactivate()
                node.trigger_cleanup()
        finally:
            node.destroy_node()
            publisher_node.destroy_node()
            bus.shutdown()
            spy.close()
    name = 'driver node (MT, periodic SYNC)' if periodic_sync else 'driver node (MT, Python SYNC)'
    return Row(name, 1.0 / period, jitter, per_sync, latency)


@contextmanager
def enabled_master(channel: str, params: dict[str, Any]) -> Iterator[DriveMaster]:
    """A master enabled by a CycleRunner, which is stopped before the caller cycles it."""
    bus = can.Bus(interface='virtual', channel=channel)
    master = DriveMaster(bus, MasterConfig.from_parameters(params))
    master.open()
    runner = CycleRunner(master).start()
    try:
        master.start_up()
        master.start_cycle()
        master.enable(timeout=10.0)
    finally:
        runner.stop()
    try:
        yield master
    finally:
        master.close()
        bus.shutdown()


class TimerNode(Node):
    """The driver's control path alone: a setpoint subscription and a cycle timer."""

    def __init__(self, master: DriveMaster, context: Context) -> None:
        super().__init__('bench_timer', context=context)
        self.master = master
        group = MutuallyExclusiveCallbackGroup()
        self.create_subscription(
            JointState, 'platform/setpoint', self._on_setpoint, 10, callback_group=group
        )
        self.create_timer(master.config.cycle_period, self._on_timer, callback_group=group)

    def _on_setpoint(self, msg: JointState) -> None:
        self.master.set_setpoint(
            parse_setpoint(msg.name, msg.position, msg.velocity, self.master.clock())
        )

    def _on_timer(self) -> None:
        self.master.cycle()
        self.master.tick()


def row_timer(context: Context, period: float, kind: str, seconds: float, samples: int) -> Row:
    channel = f'bench-{next(_channels)}'
    params = relaxed_params(channel, period)
    with drives_on(channel, params), enabled_master(channel, params) as master:
        spy = Spy(channel)
        node = TimerNode(master, context)
        publisher_node, publish = setpoint_publisher(context)
        executor = (
            EventsExecutor(context=context)
            if kind == 'events'
            else SingleThreadedExecutor(context=context)
        )
        executor.add_node(node)
        # Spun by this (the main) thread: EventsExecutor.spin() on another thread fires a
        # timer once and never returns from shutdown() (rclpy 7.1.6); the measurement runs
        # on a thread of its own instead.
        done = threading.Event()
        result: list[Any] = []

        def work() -> None:
            try:
                result.append(measure(spy, publish, period, seconds, samples))
            finally:
                done.set()

        worker = threading.Thread(target=work, daemon=True)
        try:
            worker.start()
            while not done.is_set():
                executor.spin_once(timeout_sec=0.05)
            worker.join()
            jitter, per_sync, latency = result[0]
        finally:
            node.destroy_node()
            publisher_node.destroy_node()
            spy.close()
    name = (
        'control timer, EventsExecutor'
        if kind == 'events'
        else 'control timer, SingleThreadedExecutor'
    )
    return Row(name, 1.0 / period, jitter, per_sync, latency)


def row_cycle_runner(period: float, seconds: float, samples: int) -> Row:
    channel = f'bench-{next(_channels)}'
    params = relaxed_params(channel, period)
    with drives_on(channel, params), enabled_master(channel, params) as master:
        spy = Spy(channel)
        runner = CycleRunner(master).start()
        try:
            jitter, per_sync, latency = measure(
                spy,
                lambda y: master.set_setpoint(
                    parse_setpoint(['yaw', 'crank'], [y, 0.0], [], master.clock())
                ),
                period,
                seconds,
                samples,
            )
        finally:
            runner.stop()
            spy.close()
    return Row(
        'CycleRunner thread (no ROS; setpoint by call)', 1.0 / period, jitter, per_sync, latency
    )


def row_canopen(context: Context, period: float, seconds: float, samples: int) -> Row:
    """The canopen package's SYNC producer and periodic RPDO1s, a subscription feeding them."""
    channel = f'bench-{next(_channels)}'
    params = relaxed_params(channel, period)
    with drives_on(channel, params), enabled_master(channel, params) as master:
        at_rest = {d.name: d.position for d in master.status().drives}
        master.close()  # hand the bus over: canopen cycles from now on, from where it is
        network = canopen.Network(can.Bus(interface='virtual', channel=channel))
        network.connect()
        spy = Spy(channel)
        nodes = {}
        for joint in ('yaw', 'crank'):
            config = SimDriveConfig.from_parameters(params, joint)
            node = network.add_node(config.node_id, drive_object_dictionary(config))
            node.rpdo.read(from_od=True)  # the drives' fixed mapping, no SDO needed
            rpdo = node.rpdo[1]
            rpdo['Controlword'].raw = 0x0F
            rpdo['Target position'].raw = (
                MasterConfig.from_parameters(params)
                .drive(joint)
                .scaling.to_counts(at_rest[joint] or 0.0)
            )
            nodes[joint] = rpdo
        scaling = MasterConfig.from_parameters(params).drive('yaw').scaling
        heartbeat = network.send_periodic(0x77F, b'\x05', 0.1)
        network.sync.start(period)
        for rpdo in nodes.values():
            rpdo.start(period)

        def on_setpoint(msg: JointState) -> None:
            nodes['yaw']['Target position'].raw = scaling.to_counts(msg.position[0])
            nodes['yaw'].update()

        sub_node = rclpy.create_node('bench_canopen', context=context)
        sub_node.create_subscription(JointState, 'platform/setpoint', on_setpoint, 10)
        publisher_node, publish = setpoint_publisher(context)
        executor = QueueOnceMultiThreadedExecutor(num_threads=2, context=context)
        executor.add_node(sub_node)
        try:
            with spinning(executor):
                jitter, per_sync, latency = measure(spy, publish, period, seconds, samples)
        finally:
            network.sync.stop()
            heartbeat.stop()
            network.disconnect()
            sub_node.destroy_node()
            publisher_node.destroy_node()
            spy.close()
    return Row(
        'canopen sync.start + rpdo[1].start (no limiter)', 1.0 / period, jitter, per_sync, latency
    )


def table(rows: list[Row]) -> str:
    head = (
        f'{"row":<48} {"Hz":>5} {"SYNC mean":>9} {"stdev":>6} {"p99|j|":>7} '
        f'{"max|j|":>7} {"RPDO/SYNC":>9} {"lat p50":>8} {"lat p99":>8} {"lat max":>8}'
    )
    lines = [head, '-' * len(head), '(SYNC period and jitter, latency: ms)']
    for r in rows:
        s, lat = r.sync, r.latency_ms
        lines.append(
            f'{r.name:<48} {r.rate_hz:>5.0f} {s.get("mean_period_ms", float("nan")):>9.3f} '
            f'{s.get("stdev_ms", float("nan")):>6.3f} '
            f'{s.get("p99_abs_jitter_ms", float("nan")):>7.3f} '
            f'{s.get("max_abs_jitter_ms", float("nan")):>7.3f} {r.rpdo_per_sync:>9.2f} '
            f'{lat.get("p50", float("nan")):>8.3f} {lat.get("p99", float("nan")):>8.3f} '
            f'{lat.get("max", float("nan")):>8.3f}'
        )
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--tiny', action='store_true', help='a smoke run: few samples')
    parser.add_argument('--seconds', type=float, default=3.0, help='s of jitter per row')
    parser.add_argument('--samples', type=int, default=40, help='latency samples per row')
    parser.add_argument('--rates', type=float, nargs='+', default=[250.0, 1000.0])
    parser.add_argument('--out', type=Path, default=REPO / 'build' / 'bench' / 'bench_driver.json')
    args = parser.parse_args(argv)
    if args.tiny:
        args.seconds, args.samples = 0.3, 2
    use_loopback_dds()
    context = Context()
    rclpy.init(context=context)
    rows: list[Row] = []
    try:
        for rate in args.rates:
            period = 1.0 / rate
            timing = (args.seconds, args.samples)
            for make, first in (
                (row_driver_node, (context, period, False)),
                (row_driver_node, (context, period, True)),
                (row_timer, (context, period, 'single')),
                (row_timer, (context, period, 'events')),
                (row_cycle_runner, (period,)),
                (row_canopen, (context, period)),
            ):
                row = make(*first, *timing)  # type: ignore[operator]
                rows.append(row)
                print(f'{row.name} @ {row.rate_hz:.0f} Hz: done', file=sys.stderr, flush=True)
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
                'bus': 'python-can virtual (in-process)',
                'step_rad': STEP,
                'rows': [r.__dict__ for r in rows],
            },
            indent=2,
        )
    )
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

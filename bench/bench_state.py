"""Benchmark: what the state node costs per drive cycle, against a bare CAN receive.

    .venv/bin/python bench/bench_state.py [--cycles 5000] [--out runs/bench/state.json]

Each row takes the same burst of drive cycles (SYNC and both drives' TPDO1, sent as
fast as the virtual bus takes them) and reports the CPU time of this process per cycle
and the cycles per second it got through:

* ``python-can Notifier, counting frames``: the receive path alone, the reference;
* ``+ PlatformStateTracker``: the core, feeding every frame and taking closed cycles;
* ``state node, SingleThreadedExecutor`` / ``MultiThreadedExecutor`` /
  ``QueueOnceMultiThreadedExecutor`` (spheroplat_ros/nodes/executor.py): the node,
  publishing joint_states, head pose and head deviation for every cycle (markers at their
  rate), until it has published them all. (rclpy's EventsExecutor cannot run it: it
  does not serve guard conditions, ros2/rclpy#1391, and the node's receive thread wakes
  the executor through one.)

Ratios against the reference row of the same run are what compare between machines;
the absolute times are printed for context. On the virtual bus sender and receiver
share this process and its GIL. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import itertools
import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can

from spheroplat_ros.core.can.pdo import encode_tpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.state.platform_state import PlatformStateTracker

PARAMS = load_parameters()
NODE_IDS = [int(PARAMS[f'drives.{j}.node_id']) for j in ('yaw', 'crank')]
DEADLINE_S = 120.0  # a guard against a hang, not a timing requirement
_channels = itertools.count()


def cycle_frames(cycles: int) -> list[can.Message]:
    """``cycles`` drive cycles: SYNC, then a TPDO1 of each drive, positions moving."""
    frames = []
    for k in range(cycles):
        frames.append(can.Message(arbitration_id=0x080, data=b'', is_extended_id=False))
        for n, node_id in enumerate(NODE_IDS):
            frames.append(
                can.Message(
                    arbitration_id=0x180 + node_id,
                    is_extended_id=False,
                    data=encode_tpdo1(0x1637, 1000 * k + 7 * n),
                )
            )
    return frames


def measure(
    name: str,
    frames: list[can.Message],
    cycles: int,
    setup: Callable[[can.BusABC], tuple[Callable[[], int], Callable[[], None]]],
) -> dict:
    """Send ``frames`` and wait until ``done()`` reaches ``cycles``; CPU s and wall s."""
    channel = f'bench-state-{next(_channels)}'
    receiver = can.Bus(interface='virtual', channel=channel)
    sender = can.Bus(interface='virtual', channel=channel)
    done, close = setup(receiver)
    try:
        time.sleep(0.5)  # let it settle (discovery, threads)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        for frame in frames:
            sender.send(frame)
        end = time.monotonic() + DEADLINE_S
        while done() < cycles:
            if time.monotonic() > end:
                raise TimeoutError(f'{name}: {done()} of {cycles} cycles')
            time.sleep(0.001)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    finally:
        close()
        sender.shutdown()
        receiver.shutdown()
    return {
        'name': name,
        'cycles': cycles,
        'cpu_us_per_cycle': cpu / cycles * 1e6,
        'cycles_per_s': cycles / wall,
    }


def bare_notifier(bus: can.BusABC) -> tuple[Callable[[], int], Callable[[], None]]:
    frames = [0]

    def count(_message: can.Message) -> None:
        frames[0] += 1

    notifier = can.Notifier(bus, [count], timeout=0.1)
    return (lambda: frames[0] // (1 + len(NODE_IDS))), notifier.stop


def tracker_only(bus: can.BusABC) -> tuple[Callable[[], int], Callable[[], None]]:
    tracker = PlatformStateTracker.from_parameters(PARAMS)
    taken = [0]
    lock = threading.Lock()

    def feed(message: can.Message) -> None:
        with lock:
            tracker.feed_message(message)
            taken[0] += len(tracker.take_cycles())

    notifier = can.Notifier(bus, [feed], timeout=0.1)
    return (lambda: taken[0]), notifier.stop


def state_node(
    executor_kind: str, backlog: int
) -> Callable[[can.BusABC], tuple[Callable[[], int], Callable[[], None]]]:
    def setup(bus: can.BusABC) -> tuple[Callable[[], int], Callable[[], None]]:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from spheroplat_ros.nodes.executor import ExecutorThread, QueueOnceMultiThreadedExecutor
        from spheroplat_ros.nodes.state_node import StateNode

        context = Context()
        rclpy.init(context=context, args=['bench', '--ros-args', '--log-level', 'warn'])
        # The whole burst may wait: a burst is not a bus, and the point is the cost.
        node = StateNode(
            bus=bus,
            context=context,
            parameter_overrides=[Parameter('state.cycle_backlog', value=backlog)],
        )
        kinds = {
            'single': SingleThreadedExecutor,
            'multi': MultiThreadedExecutor,
            'queue-once': QueueOnceMultiThreadedExecutor,
        }
        executor = kinds[executor_kind](context=context)
        executor.add_node(node)
        spinner = ExecutorThread(executor).start()

        def close() -> None:
            spinner.stop()
            node.destroy_node()
            rclpy.try_shutdown(context=context)

        return (lambda: int(node.tracker_report()['cycles published'])), close

    return setup


def run(cycles: int) -> list[dict]:
    """Measure every row on the same burst of ``cycles`` cycles."""
    frames = cycle_frames(cycles)
    setups = {
        'python-can Notifier, counting frames': bare_notifier,
        '+ PlatformStateTracker': tracker_only,
        'state node, SingleThreadedExecutor': state_node('single', cycles),
        'state node, MultiThreadedExecutor': state_node('multi', cycles),
        'state node, QueueOnceMultiThreadedExecutor': state_node('queue-once', cycles),
    }
    rows = [measure(name, frames, cycles, setup) for name, setup in setups.items()]
    reference = rows[0]['cpu_us_per_cycle']
    for row in rows:
        row['cpu_vs_reference'] = row['cpu_us_per_cycle'] / reference
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cycles', type=int, default=5000)
    parser.add_argument('--tiny', action='store_true', help='200 cycles (smoke test)')
    parser.add_argument('--out', type=Path, default=Path('runs/bench/state.json'))
    args = parser.parse_args(argv)
    cycles = 200 if args.tiny else args.cycles
    rows = run(cycles)
    print(f'{"row":42s} {"CPU µs/cycle":>13s} {"x reference":>12s} {"cycles/s":>10s}')
    for row in rows:
        print(
            f'{row["name"]:42s} {row["cpu_us_per_cycle"]:13.1f} '
            f'{row["cpu_vs_reference"]:12.1f} {row["cycles_per_s"]:10.0f}'
        )
    print(f'({cycles} cycles of {1 + len(NODE_IDS)} frames, virtual bus, one process)')
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({'cycles': cycles, 'rows': rows}, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

"""A frozen driver at the shipped timing: the drives fault by their heartbeat consumer.

The process-fault campaign (test_process_faults.py) runs the whole chain at loosened
timing and normal scheduling, so that it holds on any host. This test runs the two
processes that keep the bus, ``sim_drive`` and ``driver``, exactly as platform.yaml
ships them: a 4 ms cycle, 100 ms heartbeats, SCHED_FIFO ``rt.priority``. Then it freezes
the driver (SIGSTOP) and reads the bus: both drives must send EMCY 0x8130 (heartbeat
consumer) once ``HEARTBEAT_TIMEOUT_FACTOR`` (3) master heartbeat periods have passed
since the driver's last heartbeat, and not before.

The times are the kernel's receive timestamps of the test's own socket (SO_TIMESTAMPNS),
so a late reader thread does not move them. The bound's slack is what the same run
measured about the machine: the worst lateness of the driver's heartbeats before the
freeze (plus one cycle), not a figure for this host.
"""

import itertools
import json
import signal
import time

import can
import pytest
from reliability_campaign import record

from spheroplat_ros.chain import ChainProcesses, bus_parameters, node, node_command
from spheroplat_ros.cli.demo import udp_bus
from spheroplat_ros.core.can.pdo import decode_emcy, decode_rpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.driver.config import HEARTBEAT_TIMEOUT_FACTOR

from conftest import PLATFORM_YAML, REPO_ROOT, BusFrameThread, fresh_domain_env, process_log_dir

PARAMS = load_parameters()
HEARTBEAT_S = float(PARAMS['can.master_heartbeat_period'])
CYCLE_S = float(PARAMS['can.cycle_period'])
MASTER_HEARTBEAT_ID = 0x700 + int(PARAMS['can.master_node_id'])
DRIVE_NODES = {int(PARAMS[f'drives.{j}.node_id']): j for j in ('yaw', 'crank')}
HEARTBEAT_CONSUMER_EMCY = 0x8130
ENABLE_OPERATION = 0x0F
REPORT = REPO_ROOT / 'build' / 'process_faults' / 'driver_freeze.json'
GUARD_S = 90.0  # a guard against a hang while the processes start, not a timing check


class Frames(BusFrameThread):
    """The driver's heartbeats, the drives' EMCYs and RPDO1 controlwords, timestamped."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(bus)
        self.heartbeats: list[float] = []
        self.emcy: dict[int, list[tuple[float, int]]] = {n: [] for n in DRIVE_NODES}
        self.controlword: dict[int, int] = {}
        self.start()

    def on_frame(self, msg: can.Message) -> None:
        node_id = msg.arbitration_id & 0x7F
        if msg.arbitration_id == MASTER_HEARTBEAT_ID:
            self.heartbeats.append(msg.timestamp)
        elif msg.arbitration_id & 0x780 == 0x080 and node_id in DRIVE_NODES:
            self.emcy[node_id].append((msg.timestamp, decode_emcy(msg.data).error_code))
        elif msg.arbitration_id & 0x780 == 0x200 and node_id in DRIVE_NODES:
            self.controlword[node_id] = decode_rpdo1(msg.data).controlword

    def snapshot(self):
        with self.lock:
            return (
                list(self.heartbeats),
                {n: list(e) for n, e in self.emcy.items()},
                dict(self.controlword),
            )


def _wait(condition, what: str, processes: ChainProcesses) -> None:
    end = time.monotonic() + GUARD_S
    while not condition():
        assert not processes.exited(), f'{processes.exited()} ended waiting for {what}'
        assert time.monotonic() < end, f'timed out waiting for {what}'
        time.sleep(0.01)


def test_a_frozen_driver_is_faulted_by_both_drives_after_three_heartbeat_periods():
    assert int(PARAMS['rt.priority']) > 0  # the shipped scheduling, as a user runs it
    bus = udp_bus('the shipped-timing freeze test')
    overrides = {**bus_parameters(bus.interface, bus.channel), 'driver.autostart': True}
    processes = ChainProcesses(process_log_dir('driver_freeze'), fresh_domain_env())
    frames = Frames(bus.open())
    stopped = False
    try:
        for name in ('sim_drive', 'driver'):
            processes.start(name, node_command(node(name), str(PLATFORM_YAML), overrides))
        _wait(
            lambda: all(frames.snapshot()[2].get(n) == ENABLE_OPERATION for n in DRIVE_NODES),
            'both drives in operation enabled',
            processes,
        )
        time.sleep(2.0)  # two seconds of heartbeats at the shipped timing, for the slack
        processes.procs['driver'].send_signal(signal.SIGSTOP)
        stopped = True
        _wait(
            lambda: all(
                any(code == HEARTBEAT_CONSUMER_EMCY for _, code in e)
                for e in frames.snapshot()[1].values()
            ),
            'EMCY 0x8130 from both drives',
            processes,
        )
        heartbeats, emcy, _ = frames.snapshot()
    finally:
        if stopped:
            processes.procs['driver'].send_signal(signal.SIGCONT)
        processes.stop_all(timeout_s=10)
        frames.close()

    consumer_s = HEARTBEAT_TIMEOUT_FACTOR * HEARTBEAT_S  # 0x1016: 3 x 100 ms
    periods = [b - a for a, b in itertools.pairwise(heartbeats)]
    assert len(periods) >= 10, periods
    slack_s = max(max(periods) - HEARTBEAT_S, 0.0) + CYCLE_S  # what this run's host did
    report = {'consumer_ms': consumer_s * 1e3, 'slack_ms': round(slack_s * 1e3, 2)}
    for node_id, joint in DRIVE_NODES.items():
        fault_s = next(t for t, code in emcy[node_id] if code == HEARTBEAT_CONSUMER_EMCY)
        last = max(t for t in heartbeats if t < fault_s)
        after_s = fault_s - last
        report[f'{joint}_emcy_after_last_heartbeat_ms'] = round(after_s * 1e3, 2)
        REPORT.parent.mkdir(parents=True, exist_ok=True)
        REPORT.write_text(json.dumps(report, indent=1) + '\n')  # for docs/reliability.md
        assert after_s == pytest.approx(consumer_s, abs=slack_s), (
            joint,
            f'EMCY 0x8130 {after_s * 1e3:.1f} ms after the last heartbeat',
            f'consumer time {consumer_s * 1e3:.0f} ms, slack {slack_s * 1e3:.1f} ms',
        )
    record(
        'process fault at the shipped timing (4 ms cycle, 100 ms heartbeats, SCHED_FIFO): '
        'the driver frozen (SIGSTOP) with the drives at rest',
        "both drives' heartbeat consumers fault them (EMCY 0x8130)",
        "3 × can.master_heartbeat_period (300 ms) after the driver's last heartbeat, "
        "within the run's heartbeat lateness + 1 cycle",
        True,  # at rest, nothing commanded after the freeze: nothing to exceed a limit
        'test/system/test_driver_freeze_shipped_timing.py::'
        'test_a_frozen_driver_is_faulted_by_both_drives_after_three_heartbeat_periods',
    )

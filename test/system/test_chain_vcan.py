"""The whole chain as separate processes on a real SocketCAN vcan0: Imu in, platform moves.

The nodes of :data:`spheroplat_ros.chain.CHAIN` (``sim_drive``, ``state``, ``driver``
with autostart, ``cueing``) run as four processes, as ``launch/sim.launch.py`` starts
them. The test publishes a simulator's ``vehicle/imu`` over DDS and reads back what the
platform did from the state node, which decodes the drives' TPDO1s on vcan0: a sustained
2 m/s² forward specific force tilts the chair back to asin(gain·2/g) (the cueing's tilt
coordination), the head stays inside its r-sphere, and the chair comes back to neutral
when the input stops. Runs where vcan0 exists:

    tools/vcan_vm.sh .venv/bin/python -m pytest -m vcan test/system/test_chain_vcan.py

The VM emulates its CPU and runs four node processes on two virtual cores: a 250 ms CAN
cycle with wider supervision times (conftest.vm_can_timing, as test_driver_vcan.py),
setpoints at 10 Hz and a 3 s setpoint timeout. What is asserted is behaviour, not timing.
"""

from __future__ import annotations

import json
import math
import time
from itertools import pairwise
from pathlib import Path

import can
import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

from spheroplat_ros.chain import CHAIN, ChainProcesses, bus_parameters, node_command
from spheroplat_ros.core.can.canopen_ids import CobFunction, cob_id
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.physics import STANDARD_GRAVITY

from conftest import (
    PLATFORM_YAML,
    REPO_ROOT,
    VM_NORMAL_SCHEDULING,
    fresh_domain_env,
    process_log_dir,
    vm_can_timing,
)

pytestmark = pytest.mark.vcan
PARAMS = load_parameters(PLATFORM_YAML)
KINEMATICS = PlatformKinematics(LinkageGeometry.from_parameters(PARAMS))
#: s without progress (a new joint state from the state node, the condition's measure
#: moving) before a wait fails: the emulated VM runs this chain 10-20x slower than the
#: host, and slower still beside a loaded host, so the bound is on progress, not on the
#: total time. HANG_S guards against a chain that creeps forever.
STALL_S = 60.0
HANG_S = 900.0
FORCE = 2.0  # m/s², forward specific force of the simulated vehicle
BUS = bus_parameters('socketcan', 'vcan0')  # driver.use_bcm_sync true: the kernel's SYNC
#: s: the whole chain needs more CPU at a short cycle than a loaded host leaves the VM
#: (conftest.vm_can_timing says what was seen). At 100 ms, in a fresh-clone suite whose
#: host had one core's worth of other work, the driver read 80 SYNCs late and heard 85
#: of the drives' 141 TPDO1s, and no SYNC came in time for 9 s: SYNC missing, rightly.
#: The chain's CPU goes with its cycle rate.
CYCLE = 0.25
VM_CAN_TIMING = vm_can_timing(CYCLE)
#: Over the parameters file and the bus, per node of the chain.
VM_OVERRIDES = {
    'sim_drive': [*VM_CAN_TIMING, '-p', 'sim.integration_step:=0.002'],
    'driver': [
        *VM_CAN_TIMING,
        '-p',
        'driver.autostart:=true',
        '-p',
        'driver.setpoint_timeout:=3.0',
    ],
    'state': VM_CAN_TIMING,
    # The test's own 20 Hz IMU stream is late by more than the shipped 0.2 s now and then
    # in the VM (its process shares two emulated cores with four nodes), and beside a
    # loaded host the cueing itself fell 1.0-1.6 s behind the clock: a stale input
    # would fade the cue towards neutral mid-test.
    'cueing': ['-p', 'cueing.output_rate:=10.0', '-p', 'cueing.stale_timeout:=5.0'],
}
#: Node name -> command line, in the chain's start order.
NODES = {
    entry.name: node_command(
        entry,
        str(PLATFORM_YAML),
        BUS,
        extra_ros_args=[*VM_NORMAL_SCHEDULING, *VM_OVERRIDES.get(entry.name, [])],
    )
    for entry in CHAIN
}
REPORT = REPO_ROOT / 'build' / 'vcan' / 'chain_tilt.json'


def tilt_of(crank_rad: float) -> float:
    return float(KINEMATICS.tilt(crank_rad))


class BusWatch(can.Listener):
    """The drives' heartbeats and TPDO1s on vcan0, by the kernel's timestamps.

    For the post-mortem of a fault: whether a drive really went silent on the bus or
    only the driver failed to hear it.
    """

    def __init__(self, node_ids: dict[str, int]) -> None:
        self.names = {cob_id(CobFunction.HEARTBEAT, n): j for j, n in node_ids.items()}
        self.tpdo_names = {cob_id(CobFunction.TPDO1, n): j for j, n in node_ids.items()}
        self.heartbeats: dict[str, list[float]] = {j: [] for j in node_ids}
        self.tpdos = dict.fromkeys(node_ids, 0)
        self.bus = can.Bus(interface='socketcan', channel='vcan0')
        self._notifier = can.Notifier(self.bus, [self], timeout=0.1)

    def on_message_received(self, msg: can.Message) -> None:
        if (joint := self.names.get(msg.arbitration_id)) is not None:
            self.heartbeats[joint].append(msg.timestamp)
        elif (joint := self.tpdo_names.get(msg.arbitration_id)) is not None:
            self.tpdos[joint] += 1

    def summary(self, since: float = -math.inf) -> dict[str, dict[str, float]]:
        """Per drive: heartbeats, the longest gap between them (s, from ``since``, Unix
        time: the driver's configuration of the heartbeats), TPDO1s seen."""
        out = {}
        for joint, stamps in self.heartbeats.items():
            times = [since, *(t for t in stamps if t >= since)] if since > -math.inf else stamps
            out[joint] = {
                'heartbeats': len(stamps),
                'tpdo1s': self.tpdos[joint],
                'max_heartbeat_gap_s': max((b - a for a, b in pairwise(times)), default=math.nan),
            }
        return out

    def close(self) -> None:
        self._notifier.stop()
        self.bus.shutdown()


class Chain:
    """The four processes and the test's node: a simulator's IMU out, the platform in."""

    def __init__(self) -> None:
        self.bus = BusWatch({j: int(PARAMS[f'drives.{j}.node_id']) for j in ('yaw', 'crank')})
        self.env = fresh_domain_env()
        self.procs = ChainProcesses(process_log_dir('chain_vcan'), self.env)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(self.env['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node('chain_vcan_test', context=self.context)
        self.joints: list[tuple[float, float]] = []  # (yaw, crank) rad, measured
        self.setpoint_cranks: list[float] = []  # rad, what the cueing commanded
        self.deviations: list[float] = []  # m, head from its neutral point
        self.driver_bus = ''
        self.active_since = -math.inf  # Unix time (s) the test first saw the driver active
        self.driver_faults = '-'
        self.driver_heard: dict[str, str] = {}  # joint -> the driver's TPDO1 count
        self.node.create_subscription(JointState, 'joint_states', self._on_joints, 1000)
        self.node.create_subscription(
            JointState,
            'platform/setpoint',
            lambda m: self.setpoint_cranks.append(float(m.position[1])),
            1000,
        )
        self.node.create_subscription(
            Float64, 'platform/head_deviation', lambda m: self.deviations.append(m.data), 1000
        )
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        self.imu = self.node.create_publisher(Imu, 'vehicle/imu', 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def start(self) -> None:
        """Start the nodes one at a time, each once the one before is up; the driver last.

        As ``spheroplat demo`` does: a node's start (its imports) is the heaviest thing
        it does, and beside a loaded host several starting at once held the simulated
        drives' heartbeats back by 10 s in the VM, which the driver, once supervising,
        rightly takes for lost drives. The driver's supervision begins with its own
        start, when the others are up.
        """
        for entry in sorted(CHAIN, key=lambda e: e.name == 'driver'):
            self.procs.start(entry.name, NODES[entry.name])
            self.wait(lambda entry=entry: self.procs.ready(entry), f'{entry.name} up')

    def _on_joints(self, message: JointState) -> None:
        position = dict(zip(message.name, message.position, strict=True))
        self.joints.append((position['yaw'], position['crank']))

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.name == 'driver: bus':
                self.driver_bus = status.message
                if status.message.startswith('active') and self.active_since == -math.inf:
                    self.active_since = time.time()
                values = {v.key: v.value for v in status.values}
                self.driver_faults = values.get('faults', '-')
            elif status.name.startswith('driver: '):
                values = {v.key: v.value for v in status.values}
                joint = status.name.removeprefix('driver: ')
                self.driver_heard[joint] = values.get('TPDO1 received', '?')

    def tilt(self) -> float:
        return tilt_of(self.joints[-1][1]) if self.joints else math.nan

    def wait(self, condition, what: str, force: float | None = None, distance=None) -> None:
        """Spin (publishing the IMU at 20 Hz if ``force`` is given) until ``condition()``.

        With ``distance()`` (how far from done), fails after STALL_S s in which it reached
        no new low; without (the start-up: processes importing, the drives booting,
        nothing to measure, over a minute beside a loaded host), only HANG_S bounds it.
        """
        started = last_progress = next_publish = time.monotonic()
        best = math.inf
        while not condition():
            for name, code in self.procs.exited().items():
                pytest.fail(f'{name} exited with {code}:\n{self.procs.log(name)}')
            if self.driver_faults != '-':  # nothing more to wait for: say what the bus saw
                pytest.fail(
                    f'driver fault while waiting for {what}: {self.driver_faults}; '
                    f'on the bus: {self.bus.summary(self.active_since)}; '
                    f'TPDO1s the driver heard: {self.driver_heard}'
                )
            now = time.monotonic()
            if distance is None:
                last_progress = now
            elif (current := distance()) < best - 1e-6:
                best, last_progress = current, now
            assert now - last_progress < STALL_S, (
                f'no progress towards {what} for {STALL_S} s (at {best})'
            )
            assert now - started < HANG_S, f'timed out waiting for {what}'
            if force is not None and time.monotonic() >= next_publish:
                message = Imu()
                message.header.stamp = self.node.get_clock().now().to_msg()
                message.linear_acceleration.x = force
                message.linear_acceleration.z = STANDARD_GRAVITY
                self.imu.publish(message)
                next_publish += 0.05
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> dict[str, tuple[int, str]]:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        # The reverse start order: the driver first (it brakes and disables the drives),
        # then the cueing, the state node and the drives.
        codes = self.procs.stop_all(60.0)
        self.bus.close()
        return {name: (code, self.procs.log(name)) for name, code in codes.items()}


@pytest.fixture(scope='module')
def chain():
    if not Path('/sys/class/net/vcan0').exists():
        pytest.fail('no vcan0 here: run inside tools/vcan_vm.sh')
    chain = Chain()
    try:
        chain.start()
    except BaseException:
        chain.close()
        raise
    yield chain
    for name, (code, output) in chain.close().items():
        assert code == 0, f'{name} exited with {code}:\n{output[-4000:]}'
        assert 'Traceback' not in output, f'{name}:\n{output[-4000:]}'


# pytest-timeout's 300 s (setup.cfg) is less than a staged start and the tilt can take in
# the emulated VM beside a loaded host; the waits' own guards (STALL_S, HANG_S) bound it.
@pytest.mark.timeout(2 * HANG_S)
def test_a_sustained_forward_force_tilts_the_platform_back_and_it_returns(chain):
    # ... and the cueing matched to this test's IMU publisher: beside a loaded host, DDS
    # discovery in the VM took longer than a minute, and an IMU nobody hears tilts nothing.
    chain.wait(
        lambda: (
            chain.driver_bus.startswith('active')
            and len(chain.joints) > 5
            and chain.imu.get_subscription_count() >= 1
        ),
        'the driver active, joint states from the state node, the cueing listening',
    )
    assert abs(chain.tilt()) < 1e-3  # at neutral before any input
    target = -math.asin(float(PARAMS['cueing.tilt.gain']) * FORCE / STANDARD_GRAVITY)
    start, started = len(chain.joints), time.monotonic()
    chain.wait(
        lambda: chain.tilt() < 0.98 * target,
        'the measured tilt toward asin(gain·2/g)',
        force=FORCE,
        distance=lambda: chain.tilt() - target,
    )
    tilt_s = time.monotonic() - started
    tilts = np.array([tilt_of(c) for _, c in chain.joints[start:]])
    assert np.all(tilts <= 1e-3), tilts.max()  # backwards only: the sign is right
    assert tilts.min() >= target - math.radians(0.5)  # no overshoot past the cue
    yaw = np.array([y for y, _ in chain.joints])
    assert np.max(np.abs(yaw)) < 1e-3  # no rotation in the input, none of the turntable
    back, commanded = len(chain.joints), len(chain.setpoint_cranks)
    chain.wait(
        lambda: abs(chain.tilt()) < math.radians(0.05),
        'the return to neutral',
        distance=lambda: abs(chain.tilt()),
    )
    # Never forward on the way back: what the chain commands, exactly (the cueing's
    # low-pass plus onset never crosses neutral on a step down) ...
    assert max(tilt_of(c) for c in chain.setpoint_cranks[commanded:]) < 1e-4
    # ... and what the chair did, within how far a drive given targets CYCLE apart runs
    # past the last one (its speed, at most the tilt rate limit, for one interval): at
    # this test's 250 ms cycle 0.5° + 0.75° (seen: 0.52°, beside a loaded host); at the
    # shipped 4 ms, 0.012°.
    run_past = float(PARAMS['cueing.tilt_rate_limit']) * CYCLE
    assert max(tilt_of(c) for _, c in chain.joints[back:]) < math.radians(0.5) + run_past
    radius = float(PARAMS['limits.head_radius'])
    assert chain.deviations and max(chain.deviations) <= radius
    assert chain.driver_bus.startswith('active'), chain.driver_bus  # no fault on the way
    REPORT.parent.mkdir(parents=True, exist_ok=True)
    REPORT.write_text(
        json.dumps(
            {
                'target_tilt_deg': math.degrees(target),
                'min_tilt_deg': math.degrees(tilts.min()),
                'seconds_to_98_percent': tilt_s,
                'joint_states': len(chain.joints),
                'bus since the driver was active': chain.bus.summary(chain.active_since),
                'max_head_deviation_mm': 1e3 * max(chain.deviations),
            },
            indent=2,
        )
    )

"""Process faults over the multi-process chain (issue 9): a node killed (SIGKILL) or
frozen (SIGSTOP) while the platform moves, and the time the chain takes to a safe state,
with the chair's peak velocity and acceleration on the way.

The chain as ``spheroplat demo`` runs it: sim_drive, state, driver (autostart) and cueing,
each a process of its own (spheroplat_ros.chain), on python-can's ``udp_multicast`` bus
on loopback. The test listens to that bus itself: the drives' TPDO1s (where the joints
are, by the kernel's receive timestamps), the driver's RPDO1s (what it commands) and the
EMCYs. It moves the platform by publishing ``vehicle/imu`` with a yaw rate (the cueing's
yaw channel follows it), and then, one after the other on the same chain:

1. **state** is killed: the control goes on (no quick stop, the drives enabled);
2. **cueing** is killed: the driver's watchdog ramps both joints to neutral within the
   limits, within ``driver.setpoint_timeout`` plus the ramp;
3. **driver** is frozen: the drives' heartbeat consumer (0x1016, 3 x
   ``can.master_heartbeat_period``) faults them (EMCY 0x8130) and they brake; then it is
   killed, and a new driver configures and activates with no step;
4. **sim_drive** is killed: the driver quick-stops (TPDO1 missing) and says FAULT.

Here there is no SCHED_FIFO and the machine is shared (docs/realtime.md), so the chain
runs at a 10 ms cycle with patient supervision (below) and each bound is the one the
supervision parameters give plus :data:`HOST_SLACK_S` for a loaded host; with the
shipped 4 ms cycle and SCHED_FIFO the same bounds hold with less slack.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from itertools import pairwise

import can
import pytest
import rclpy
from reliability_campaign import record
from sensor_msgs.msg import Imu

from spheroplat_ros.chain import ChainProcesses, bus_parameters, node, node_command
from spheroplat_ros.cli.demo import udp_bus
from spheroplat_ros.core.can.pdo import decode_emcy, decode_rpdo1, decode_tpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.motion.limits import platform_limits
from spheroplat_ros.core.physics import STANDARD_GRAVITY

from conftest import PLATFORM_YAML, BusFrameThread, fresh_domain_env, process_log_dir

PARAMS = load_parameters()
CYCLE_S = 0.01
#: s, the driver's and the drives' heartbeat (consumers time out at 3x). At 0.2 s the
#: drives' consumer fired once in five runs here (load 8 on 2 cores, no SCHED_FIFO):
#: the driver's heartbeat was more than 0.6 s late just as the cueing was killed.
HEARTBEAT_S = 0.5
TPDO_MISSING_CYCLES = 30
SETPOINT_TIMEOUT_S = float(PARAMS['driver.setpoint_timeout'])
#: s added to each bound for a shared host without real-time scheduling.
HOST_SLACK_S = 1.0
TIMING = {
    'can.cycle_period': CYCLE_S,
    'can.tpdo_missing_cycles': TPDO_MISSING_CYCLES,
    'can.master_heartbeat_period': HEARTBEAT_S,
    'can.drive_heartbeat_period': HEARTBEAT_S,
    'drives.yaw.following_error_window': 2_000_000,
    'drives.crank.following_error_window': 4_000_000,
    'driver.sdo_timeout': 3.0,
    'driver.startup_timeout': 30.0,
    'driver.autostart': True,
    'rt.priority': 0,
    'cueing.output_rate': 100.0,
}
JOINTS = {1: 'yaw', 2: 'crank'}
SCALING = {j: JointScaling.from_parameters(PARAMS, j) for j in JOINTS.values()}
_JOINT_LIMITS = platform_limits(
    PARAMS, PlatformKinematics(LinkageGeometry.from_parameters(PARAMS))
)
#: (rad/s, rad/s²) per joint: the speed the driver commands at most, and the deceleration
#: the drive itself can brake at (a heartbeat or quick stop is the drive's own ramp).
LIMITS = {
    j: (_JOINT_LIMITS[j].max_velocity, float(PARAMS[f'drives.{j}.max_acceleration']))
    for j in JOINTS.values()
}
#: How much the bunching of receive timestamps may inflate a measured peak (above).
TIMESTAMP_MARGIN = 1.5
QUICK_STOP, ENABLE_OPERATION = 0x02, 0x0F
START_S = 90.0  # a guard against a hang while the chain starts, not a timing check


class BusLog(BusFrameThread):
    """Every frame of interest on the chain's bus, by a thread of the test's own."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(bus)
        self.tpdo: dict[int, list[tuple[float, int]]] = {1: [], 2: []}
        self.rpdo: dict[int, list[tuple[float, int, int]]] = {1: [], 2: []}
        self.emcy: list[tuple[float, int, int]] = []
        self.start()

    def on_frame(self, msg: can.Message) -> None:
        function, node_id = msg.arbitration_id & 0x780, msg.arbitration_id & 0x7F
        try:
            if function == 0x180 and node_id in JOINTS:
                self.tpdo[node_id].append((msg.timestamp, decode_tpdo1(msg.data).position_counts))
            elif function == 0x200 and node_id in JOINTS:
                rpdo = decode_rpdo1(msg.data)
                self.rpdo[node_id].append((time.monotonic(), rpdo.controlword, rpdo.target_counts))
            elif function == 0x080 and node_id in JOINTS:
                self.emcy.append((time.monotonic(), node_id, decode_emcy(msg.data).error_code))
        except ValueError:
            pass

    def rpdos(self, node_id: int, since: float) -> list[tuple[float, int, int]]:
        with self.lock:
            return [r for r in self.rpdo[node_id] if r[0] >= since]

    def positions(self, node_id: int, since_unix: float) -> list[tuple[float, float]]:
        """(receive time, s Unix; position, rad) of each TPDO1 since ``since_unix``."""
        scaling = SCALING[JOINTS[node_id]]
        with self.lock:
            return [(t, scaling.to_rad(c)) for t, c in self.tpdo[node_id] if t >= since_unix]


def _rates(samples: list[tuple[float, float]], window_s: float) -> list[tuple[float, float]]:
    """(mid time, rate) of (t, x) samples: the difference over each ``window_s`` window."""
    out = []
    j = 0
    for i, (t, x) in enumerate(samples):
        while j < i and t - samples[j][0] > window_s:
            j += 1
        t0, x0 = samples[j]
        if t - t0 >= window_s * 0.8:
            out.append(((t + t0) / 2, (x - x0) / (t - t0)))
    return out


def peaks(samples: list[tuple[float, float]], window_s: float = 0.3) -> tuple[float, float]:
    """Peak |velocity| and |acceleration| of (t, x) samples, over ``window_s`` windows.

    Differences over a window, not sample to sample: the receive timestamps of a loaded
    host jitter by milliseconds, which a 10 ms difference would turn into false peaks.
    A mean over a window never exceeds the peak it averages.
    """
    velocities = _rates(samples, window_s)
    accelerations = _rates(velocities, window_s)
    return (
        max((abs(v) for _, v in velocities), default=0.0),
        max((abs(a) for _, a in accelerations), default=0.0),
    )


class Chain:
    def __init__(self, log_dir) -> None:
        self.env = fresh_domain_env()
        self.bus = udp_bus('the process-fault test')
        self.overrides = {**bus_parameters(self.bus.interface, self.bus.channel), **TIMING}
        self.processes = ChainProcesses(log_dir, self.env)
        self.alive: set[str] = set()  # the processes that should be running
        self.log = BusLog(self.bus.open())
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(self.env['ROS_DOMAIN_ID']))
        self.peer = rclpy.create_node('process_fault_vehicle', context=self.context)
        self.imu = self.peer.create_publisher(Imu, 'vehicle/imu', 10)
        self._stop = threading.Event()
        self.yaw_rate = 0.0
        self._publisher = threading.Thread(target=self._publish, daemon=True)
        self._publisher.start()

    def _publish(self) -> None:
        while not self._stop.is_set():
            m = Imu()
            m.linear_acceleration.z = STANDARD_GRAVITY
            m.angular_velocity.z = self.yaw_rate
            self.imu.publish(m)
            time.sleep(0.02)

    def start(self, name: str) -> None:
        entry = node(name)
        self.processes.start(name, node_command(entry, str(PLATFORM_YAML), self.overrides))

    def signal(self, name: str, sig: int) -> float:
        self.processes.procs[name].send_signal(sig)
        return time.monotonic()

    def wait(self, condition, what: str, timeout_s: float = START_S) -> float:
        end = time.monotonic() + timeout_s
        while not condition():
            exited = {n: c for n, c in self.processes.exited().items() if n in self.alive}
            assert not exited, f'{exited} ended waiting for {what}'
            if time.monotonic() >= end:
                said = what() if callable(what) else what
                raise AssertionError(f'timed out ({timeout_s:.1f} s) waiting for {said}')
            time.sleep(0.01)
        return time.monotonic()

    def enabled(self, since: float) -> bool:
        """Both drives commanded in operation enabled (RPDO1 0x0F) lately."""
        return all(
            (r := self.log.rpdos(n, since)) and r[-1][1] == ENABLE_OPERATION for n in JOINTS
        )

    def close(self) -> None:
        self._stop.set()
        self._publisher.join(timeout=5)
        self.processes.stop_all(timeout_s=10)
        self.log.close()
        self.peer.destroy_node()
        rclpy.try_shutdown(context=self.context)


def assert_limits(chain: Chain, since_unix: float, what: str) -> dict[str, tuple[float, float]]:
    """The chair's peak speed and acceleration per joint since ``since_unix``, checked.

    Measured from the TPDO1s' receive times on a loaded host, which bunch when a process
    is held up (seen: 2.7 rad/s over a 0.1 s window where the commanded targets never
    exceeded 1.5 rad/s; 0.3 s windows since): checked against what the drive itself can
    do (``drives.*``), with a margin for that; the strict check is the driver's targets
    (:func:`steps_within_limits`).
    """
    out = {}
    for node_id, joint in JOINTS.items():
        peak_v, peak_a = peaks(chain.log.positions(node_id, since_unix))
        drive_v = float(PARAMS[f'drives.{joint}.max_velocity'])
        drive_a = float(PARAMS[f'drives.{joint}.max_acceleration'])
        assert peak_v <= drive_v * TIMESTAMP_MARGIN, (what, joint, peak_v, drive_v)
        assert peak_a <= drive_a * TIMESTAMP_MARGIN**2, (what, joint, peak_a, drive_a)
        out[joint] = (round(peak_v, 3), round(peak_a, 3))
    return out


def steps_within_limits(chain: Chain, since: float) -> None:
    for node_id, joint in JOINTS.items():
        max_v = LIMITS[joint][0]
        step = max_v * CYCLE_S * SCALING[joint].counts_per_rad + 1
        frames = chain.log.rpdos(node_id, since)
        for (_, _, a), (_, cw, b) in pairwise(frames):
            if cw == ENABLE_OPERATION:
                assert abs(b - a) <= step, (joint, a, b, step)


@pytest.fixture(scope='module')
def chain():
    c = Chain(process_log_dir('process_faults'))
    try:
        for name in ('sim_drive', 'state', 'driver', 'cueing'):
            c.start(name)
            c.alive.add(name)
        start = time.monotonic()
        c.wait(lambda: c.enabled(start), 'both drives enabled by the driver')
        yield c
    finally:
        c.close()


def moving(chain: Chain) -> float:
    """Turn the vehicle the other way until the yaw joint moves; return when it did.

    The other way each time: the cueing's yaw channel washes a steady turn out, so the
    joint comes to rest under a constant rate.
    """
    chain.yaw_rate = -chain.yaw_rate if chain.yaw_rate else 0.6
    since = time.time()

    def yaw_moved():
        samples = chain.log.positions(1, since)
        return len(samples) > 10 and abs(samples[-1][1] - samples[0][1]) > 0.02

    return chain.wait(yaw_moved, 'the yaw joint moving', timeout_s=30.0)


def test_process_faults_end_in_a_safe_state_within_their_bounds(chain):
    report = {}
    # 1. state dies: the control is unaffected.
    moving(chain)
    killed = chain.signal('state', signal.SIGKILL)
    chain.alive.discard('state')
    time.sleep(2.0)
    for node_id in JOINTS:
        assert {cw for _, cw, _ in chain.log.rpdos(node_id, killed)} == {ENABLE_OPERATION}
    report['state'] = 'unaffected'

    # 2. cueing dies mid-turn: the watchdog ramps to neutral within the limits.
    moving(chain)
    since_unix = time.time()
    killed = chain.signal('cueing', signal.SIGKILL)
    chain.alive.discard('cueing')
    neutral = {n: SCALING[j].to_counts(_JOINT_LIMITS[j].range.neutral) for n, j in JOINTS.items()}

    def at_neutral():
        return all(
            (r := chain.log.rpdos(n, killed)) and abs(r[-1][2] - neutral[n]) <= 1 for n in JOINTS
        )

    ramp_cycles = 0.0
    for node_id, joint in JOINTS.items():
        limits = _JOINT_LIMITS[joint]
        # Where the driver had the joint going when the cueing died (its last target),
        # and how far on it may run until the watchdog fires.
        before = [r for r in chain.log.rpdos(node_id, killed - 1.0) if r[0] < killed]
        target = SCALING[joint].to_rad(before[-1][2])
        v, a = limits.max_velocity * CYCLE_S, limits.max_acceleration * CYCLE_S**2  # a cycle
        away = abs(target - limits.range.neutral) + limits.max_velocity * SETPOINT_TIMEOUT_S
        ramp_cycles = max(ramp_cycles, away / v + 2 * v / a)  # at speed, starting, braking
    # In cycles of the driver, not seconds: on a loaded host without SCHED_FIFO a late
    # cycle moves the next a full period on (no catch-up burst), so the ramp takes more
    # time but never more cycles. The watchdog itself is on the clock.
    safe = chain.wait(at_neutral, 'the ramp to neutral', timeout_s=60.0)
    watchdog_cycles = sum(
        1 for t, _, _ in chain.log.rpdos(1, killed) if t <= killed + SETPOINT_TIMEOUT_S
    )
    cycles = len([r for r in chain.log.rpdos(1, killed) if r[0] <= safe])
    bound_cycles = watchdog_cycles + ramp_cycles + 10
    assert cycles <= bound_cycles, (cycles, bound_cycles)
    assert chain.enabled(safe - 0.1)  # no fault: a ramp, not a quick stop
    steps_within_limits(chain, killed)
    report['cueing'] = (
        safe - killed,
        cycles,
        bound_cycles,
        assert_limits(chain, since_unix, 'cueing'),
    )

    # 3. the driver freezes mid-turn (a new cueing moving it): the drives' heartbeat
    # consumer stops them.
    del chain.processes.procs['cueing']
    chain.start('cueing')
    chain.alive.add('cueing')
    moving(chain)
    since_unix = time.time()
    emcys = len(chain.log.emcy)
    frozen = chain.signal('driver', signal.SIGSTOP)
    bound = 3 * HEARTBEAT_S + HOST_SLACK_S
    safe = chain.wait(
        lambda: (
            {c for _, _, c in chain.log.emcy[emcys:]} >= {0x8130}
            and {n for _, n, c in chain.log.emcy[emcys:] if c == 0x8130} == set(JOINTS)
        ),
        'EMCY 0x8130 (heartbeat consumer) from both drives',
        timeout_s=bound,
    )
    report['driver frozen'] = (safe - frozen, bound, assert_limits(chain, since_unix, 'driver'))
    # ... and is killed; a new driver comes up with no step.
    chain.signal('driver', signal.SIGKILL)
    chain.processes.procs['driver'].wait(10)
    del chain.processes.procs['driver']
    restarted = time.monotonic()
    chain.start('driver')
    chain.wait(lambda: chain.enabled(restarted), 'the new driver enabling the drives')
    time.sleep(1.0)
    steps_within_limits(chain, restarted)

    # 4. sim_drive dies: the driver quick-stops both drives.
    killed = chain.signal('sim_drive', signal.SIGKILL)
    chain.alive.discard('sim_drive')
    bound = TPDO_MISSING_CYCLES * CYCLE_S + HOST_SLACK_S
    safe = chain.wait(
        lambda: all((r := chain.log.rpdos(n, killed)) and r[-1][1] == QUICK_STOP for n in JOINTS),
        'quick stop RPDO1s to both drives',
        timeout_s=bound,
    )
    chain.wait(lambda: 'FAULT' in chain.processes.log('driver'), 'the driver saying FAULT', 5.0)
    report['sim_drive'] = (safe - killed, bound)
    print('process faults (s to safe, bound; peaks rad/s, rad/s² per joint):', report)
    assert all(math.isfinite(v[0]) for k, v in report.items() if k != 'state')
    for fault, outcome, safe_in in ROWS:
        record(fault, outcome, safe_in, True, f'{THIS}::{TEST}')


THIS = 'test/system/test_process_faults.py'
TEST = 'test_process_faults_end_in_a_safe_state_within_their_bounds'
#: The table's rows: the bounds this test asserts (its measured times it prints).
ROWS = (
    (
        'process fault: the state node killed (SIGKILL) mid-turn',
        'the control unaffected: RPDO1 0x0F throughout, both drives enabled',
        'n/a (nothing to stop)',
    ),
    (
        'process fault: the cueing killed (SIGKILL) mid-turn',
        "the driver's watchdog ramps both joints to neutral within the limits, no fault",
        '≤ driver.setpoint_timeout, then the ramp at the limits (counted in driver cycles)',
    ),
    (
        'process fault: the driver frozen (SIGSTOP) mid-turn, then killed and started again',
        "both drives' heartbeat consumers fault them (EMCY 0x8130) and they brake; the new "
        'driver configures and activates with no step',
        '≤ 3 × can.master_heartbeat_period + 1 s (host slack)',
    ),
    (
        'process fault: sim_drive killed (SIGKILL)',
        'TPDO1 missing: the driver quick-stops both drives and logs FAULT',
        '≤ can.tpdo_missing_cycles cycles + 1 s (host slack)',
    ),
)

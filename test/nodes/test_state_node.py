"""The state node in-process: a virtual CAN bus injected, a private rclpy context, and a
listener node that checks what it publishes against the kinematics core."""

import itertools
import math
import time

import can
import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from visualization_msgs.msg import Marker, MarkerArray

from spheroplat_ros.core.can.pdo import encode_tpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.motion.kinematics import JOINT_NAMES, LinkageGeometry, PlatformKinematics
from spheroplat_ros.nodes.state_node import StateNode

from conftest import private_context

PARAMS = load_parameters()
KIN = PlatformKinematics(LinkageGeometry.from_parameters(PARAMS))
SCALING = {j: JointScaling.from_parameters(PARAMS, j) for j in ('yaw', 'crank')}
NODE = {j: int(PARAMS[f'drives.{j}.node_id']) for j in ('yaw', 'crank')}
_channels = itertools.count()
DEADLINE = 20.0  # s: a safety net against a hang, not a timing check


class Harness:
    """A StateNode on a private virtual bus and context, with a listener beside it."""

    def __init__(self, context: Context, **overrides) -> None:
        channel = f'state-node-test-{next(_channels)}'
        self.node_bus = can.Bus(interface='virtual', channel=channel)
        # preserve_timestamps: the frames carry the synthesised sample times.
        self.sender = can.Bus(interface='virtual', channel=channel, preserve_timestamps=True)
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        self.node = StateNode(bus=self.node_bus, context=context, parameter_overrides=params)
        self.listener = rclpy.create_node('state_test_listener', context=context)
        self.got: dict[str, list] = {
            'joints': [],
            'pose': [],
            'deviation': [],
            'markers': [],
            'diagnostics': [],
        }
        for kind, topic, got in (
            (JointState, 'joint_states', 'joints'),
            (PoseStamped, 'platform/head_pose', 'pose'),
            (Float64, 'platform/head_deviation', 'deviation'),
            (MarkerArray, 'platform/markers', 'markers'),
            (DiagnosticArray, '/diagnostics', 'diagnostics'),
        ):
            self.listener.create_subscription(kind, topic, self.got[got].append, 50)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.listener)

    def send(self, arbitration_id: int, data: bytes, timestamp: float) -> None:
        self.sender.send(
            can.Message(
                arbitration_id=arbitration_id, data=data, is_extended_id=False, timestamp=timestamp
            )
        )

    def send_pose(self, yaw: float, crank: float, timestamp: float) -> None:
        for joint, angle in (('yaw', yaw), ('crank', crank)):
            counts = SCALING[joint].to_counts(angle)
            self.send(0x180 + NODE[joint], encode_tpdo1(0x1627, counts), timestamp)

    def spin_until(self, condition) -> None:
        end = time.monotonic() + DEADLINE
        while not condition():
            assert time.monotonic() < end, 'the node did not publish what was expected'
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.listener.destroy_node()
        self.sender.shutdown()
        self.node_bus.shutdown()


@pytest.fixture
def harness():
    context = private_context()
    made = []

    def make(**overrides) -> Harness:
        made.append(Harness(context, **overrides))
        return made[-1]

    try:
        yield make
    finally:
        for h in made:
            h.close()
        rclpy.try_shutdown(context=context)


def _near(values, expected, tol) -> bool:
    return len(values) == len(expected) and all(
        abs(v - e) <= tol for v, e in zip(values, expected, strict=True)
    )


def test_publishes_joint_states_head_pose_deviation_and_markers(harness):
    h = harness(**{'state.marker_rate': 200.0})
    yaw, crank, rate = 0.8, 0.2, 0.25  # rad, rad, rad/s of the crank
    t0 = 1000.0
    # A short constant-rate crank motion at 100 Hz, with foreign traffic between.
    for k in range(10):
        t = t0 + 0.01 * k
        h.send_pose(yaw, crank + rate * (t - t0), t)
        h.send(0x605, bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]), t)  # SDO to node 5
        h.send(0x000, bytes([0x01, 0x00]), t)  # NMT start all
    final_crank = crank + rate * 0.09
    res = SCALING['crank'].resolution_rad
    coupler, output = (float(v) for v in KIN.passive_joints(final_crank))
    expected = [yaw, final_crank, coupler, output]

    # One message per cycle on each per-cycle topic: ten cycles, ten of each.
    h.spin_until(lambda: min(len(h.got[k]) for k in ('joints', 'pose', 'deviation')) >= 10)
    h.executor.spin_once(timeout_sec=0.1)
    assert [len(h.got[k]) for k in ('joints', 'pose', 'deviation')] == [10, 10, 10]
    assert _near(h.got['joints'][-1].position, expected, 1e-5)
    joints = h.got['joints'][-1]
    assert list(joints.name) == list(JOINT_NAMES)
    assert abs(joints.position[0] - yaw) <= SCALING['yaw'].resolution_rad
    assert abs(joints.position[1] - final_crank) <= res
    # Velocity: the least-squares slope of the last samples, exact up to quantisation.
    assert joints.velocity[0] == pytest.approx(0.0, abs=1e-9)
    assert joints.velocity[1] == pytest.approx(rate, abs=res / 0.01)
    assert all(math.isfinite(v) for v in (*joints.position, *joints.velocity))

    pose = h.got['pose'][-1]
    np.testing.assert_allclose(
        [pose.pose.position.x, pose.pose.position.y, pose.pose.position.z],
        KIN.head_position(yaw, final_crank),
        atol=1e-5,
    )
    assert pose.header.frame_id == 'base_link'
    q = pose.pose.orientation
    np.testing.assert_allclose(
        [q.x, q.y, q.z, q.w], KIN.chair_quaternion(yaw, final_crank), atol=1e-5
    )
    assert h.got['deviation'][-1].data == pytest.approx(
        float(KIN.head_deviation(final_crank)), abs=1e-5
    )

    def drawn_final():
        if not h.got['markers']:
            return False
        head = {(m.ns, m.id): m for m in h.got['markers'][-1].markers}[('head_centre', 0)]
        p = head.pose.position
        return _near([p.x, p.y, p.z], list(KIN.head_position(yaw, final_crank)), 1e-5)

    h.spin_until(drawn_final)  # the markers follow the newest state at marker_rate
    markers = h.got['markers'][-1].markers
    by_ns = {(m.ns, m.id): m for m in markers}
    assert all(m.header.frame_id == 'base_link' for m in markers)
    head_marker = by_ns[('head_centre', 0)].pose.position
    np.testing.assert_allclose(
        [head_marker.x, head_marker.y, head_marker.z],
        KIN.head_position(yaw, final_crank),
        atol=1e-5,
    )
    sphere = by_ns[('head_sphere', 0)]
    assert sphere.type == Marker.SPHERE
    assert sphere.scale.x == pytest.approx(2 * PARAMS['limits.head_radius'])
    assert by_ns[('coupler', 0)].type == Marker.CYLINDER
    assert h.node.tracker_report()['malformed frames'] == '0'
    assert int(h.node.tracker_report()['ignored sdo_rx']) == 10


def _send_cycles(h: Harness, count: int, t0: float, yaw_only_from: int | None = None):
    """``count`` drive cycles (SYNC, TPDO1s); returns the (yaw, crank) counts sent."""
    sent = []
    for k in range(count):
        t = t0 + 0.004 * k
        h.send(0x080, b'', t)
        counts = (1000 + 3 * k, -500 + 5 * k)
        for joint, value in zip(('yaw', 'crank'), counts, strict=True):
            if joint == 'crank' and yaw_only_from is not None and k >= yaw_only_from:
                continue  # the crank drive fell silent
            h.send(0x180 + NODE[joint], encode_tpdo1(0x1627, value), t)
        sent.append(counts)
    return sent


def _wait_received(h: Harness, cycles: int) -> None:
    end = time.monotonic() + DEADLINE
    while int(h.node.tracker_report()['cycles']) < cycles:
        assert time.monotonic() < end, h.node.tracker_report()
        time.sleep(0.01)


def _every_joint_state(h: Harness) -> list:
    """Subscribe deep enough for every message of a test; return once matched."""
    every: list = []
    h.listener.create_subscription(JointState, 'joint_states', every.append, 1000)
    h.spin_until(lambda: h.node.count_subscribers('joint_states') >= 2)
    return every


def _positions(h: Harness, got: list) -> list[tuple[float, float]]:
    return [(m.position[0], m.position[1]) for m in got]


def _in_rad(sent: list[tuple[int, int]]) -> list[tuple[float, float]]:
    """(yaw, crank) counts as sent -> the positions (rad) the node must publish."""
    return [(SCALING['yaw'].to_rad(y), SCALING['crank'].to_rad(c)) for y, c in sent]


def test_every_cycle_is_published_once_in_order_even_after_a_stall(harness):
    h = harness()
    every = _every_joint_state(h)
    # 300 cycles (1.2 s of bus time) arrive while the executor does not run at all.
    sent = _send_cycles(h, 300, 50.0)
    _wait_received(h, 300)
    h.spin_until(lambda: len(every) >= 300)
    h.executor.spin_once(timeout_sec=0.2)
    expected = _in_rad(sent)
    assert _positions(h, every) == expected  # every cycle, once, in order, to the count
    stamps = [Time.from_msg(m.header.stamp).nanoseconds for m in every]
    assert stamps == sorted(stamps)
    report = h.node.tracker_report()
    assert report['incomplete cycles'] == '0'


def test_a_cycle_is_stamped_when_its_tpdo1s_reached_the_bus(harness):
    h = harness()
    every = _every_joint_state(h)
    measured = time.time() - 0.3  # the bus took them 0.3 s ago; the node sees them now
    _send_cycles(h, 3, measured)
    h.spin_until(lambda: len(every) >= 3)
    stamps = [Time.from_msg(m.header.stamp).nanoseconds * 1e-9 for m in every]
    assert stamps == pytest.approx([measured + 0.004 * k for k in range(3)], abs=1e-6)


def test_every_nth_cycle_is_published_counted_from_the_first(harness):
    h = harness(**{'state.cycles_per_publish': 5})
    every = _every_joint_state(h)
    sent = _send_cycles(h, 23, 55.0)
    _wait_received(h, 23)
    h.spin_until(lambda: len(every) >= 5)
    h.executor.spin_once(timeout_sec=0.2)
    expected = _in_rad(sent[::5])
    assert _positions(h, every) == expected  # cycles 0, 5, 10, 15, 20
    assert h.node.tracker_report()['cycles published'] == '5'


def test_a_silent_drive_still_closes_cycles_at_sync_marked_incomplete(harness):
    h = harness(**{'state.diagnostic_period': 0.1})
    every = _every_joint_state(h)
    sent = _send_cycles(h, 20, 60.0, yaw_only_from=10)
    h.send(0x080, b'', 60.08)  # the SYNC that closes the last cycle
    _wait_received(h, 20)
    h.spin_until(lambda: len(every) >= 20)
    crank_last = SCALING['crank'].to_rad(sent[9][1])
    assert _positions(h, every)[10:] == [
        (SCALING['yaw'].to_rad(y), crank_last) for y, _ in sent[10:]
    ]
    assert h.node.tracker_report()['incomplete cycles'] == '10'


def test_a_full_backlog_drops_the_oldest_cycles_and_says_so(harness):
    h = harness(**{'state.cycle_backlog': 20, 'state.diagnostic_period': 0.1})
    every = _every_joint_state(h)
    sent = _send_cycles(h, 50, 70.0)
    _wait_received(h, 50)

    def warned():
        return any(
            s.level == DiagnosticStatus.WARN and 'dropped' in s.message
            for array in h.got['diagnostics']
            for s in array.status
        )

    h.spin_until(lambda: len(every) >= 20 and warned())
    expected = _in_rad(sent[30:])
    assert _positions(h, every) == expected  # the newest 20, the oldest 30 counted
    drives = next(
        s
        for a in h.got['diagnostics']
        for s in a.status
        if 'drives' in s.name and 'dropped' in s.message
    )
    values = {kv.key: kv.value for kv in drives.values}
    assert values['cycles dropped (backlog full)'] == '30'


def test_wrong_length_frame_is_counted_and_reported_not_trusted(harness):
    h = harness(**{'state.marker_rate': 200.0, 'state.diagnostic_period': 0.1})
    h.send_pose(0.3, 0.1, 5.0)
    h.spin_until(lambda: h.got['joints'])
    before = list(h.got['joints'][-1].position)
    # A TPDO1 on the yaw drive's id with 8 bytes (a foreign I/O module's length).
    h.send(0x180 + NODE['yaw'], encode_tpdo1(0x1627, 123456) + b'\x00\x00', 5.01)

    def warned():
        return any(
            s.level == DiagnosticStatus.WARN and 'refused' in s.message
            for array in h.got['diagnostics']
            for s in array.status
        )

    h.spin_until(warned)
    assert h.node.tracker_report()['malformed frames'] == '1'
    assert list(h.got['joints'][-1].position) == before
    drives = next(s for s in h.got['diagnostics'][-1].status if 'drives' in s.name)
    assert any(kv.key == 'malformed frames' and kv.value == '1' for kv in drives.values)


def test_head_radius_can_change_at_run_time_and_bad_values_are_refused(harness):
    h = harness(**{'state.diagnostic_period': 0.1})
    _, hi = KIN.crank_limits(PARAMS['limits.tilt'])
    h.send_pose(0.0, hi, 1.0)
    deviation = float(KIN.head_deviation(hi))

    def head_status(level):
        def check():
            return any(
                s.level == level and 'head' in s.name
                for a in h.got['diagnostics'][-1:]
                for s in a.status
            )

        return check

    ok = h.node.set_parameters([Parameter('limits.head_radius', value=deviation * 2)])
    assert ok[0].successful
    h.spin_until(head_status(DiagnosticStatus.OK))
    ok = h.node.set_parameters([Parameter('limits.head_radius', value=deviation / 2)])
    assert ok[0].successful
    h.got['diagnostics'].clear()
    h.spin_until(head_status(DiagnosticStatus.WARN))
    refused = h.node.set_parameters([Parameter('limits.head_radius', value=-1.0)])
    assert not refused[0].successful
    read_only = h.node.set_parameters([Parameter('geometry.coupler', value=1.0)])
    assert not read_only[0].successful


def test_unreachable_crank_publishes_the_drives_and_no_made_up_pose(harness):
    # A linkage with limited crank travel (the shipped drag link turns a full circle).
    limited = {
        'geometry.ground_link': 0.5,
        'geometry.input_crank': 0.5,
        'geometry.coupler': 0.9,
        'geometry.output_crank': 0.5,
    }
    h = harness(**{'state.marker_rate': 200.0, 'state.diagnostic_period': 0.1, **limited})
    kin = PlatformKinematics(LinkageGeometry.from_parameters({**PARAMS, **limited}))
    lo, hi = kin.reachable_crank
    assert hi - lo < 2 * math.pi  # limited travel
    h.send_pose(0.0, lo - 0.3, 1.0)
    h.spin_until(
        lambda: (
            h.got['joints']
            and any(
                s.level == DiagnosticStatus.ERROR for a in h.got['diagnostics'] for s in a.status
            )
        )
    )
    assert list(h.got['joints'][-1].name) == ['yaw', 'crank']
    assert h.got['pose'] == [] and h.got['markers'] == []


@pytest.mark.parametrize(
    'name, value',
    [
        ('drives.yaw.direction', 0),
        ('geometry.assembly', 'sideways'),
        ('state.marker_rate', 0.0),
        ('state.cycle_backlog', 0),
        ('drives.crank.node_id', 128),
    ],
)
def test_bad_parameters_are_refused_at_start(name, value):
    from rclpy.exceptions import InvalidParameterValueException

    context = private_context()
    bus = can.Bus(interface='virtual', channel=f'state-node-test-{next(_channels)}')
    try:
        with pytest.raises(InvalidParameterValueException):
            StateNode(bus=bus, context=context, parameter_overrides=[Parameter(name, value=value)])
    finally:
        bus.shutdown()
        rclpy.try_shutdown(context=context)

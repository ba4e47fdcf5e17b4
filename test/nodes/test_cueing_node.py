"""The cueing node in-process, with a private rclpy Context: topics, parameters, refusals."""

import math
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

from spheroplat_ros.core.physics import STANDARD_GRAVITY
from spheroplat_ros.nodes.cueing_node import (
    MPC_FALLBACKS,
    MPC_SOLVES,
    SETPOINT_READERS,
    CueingNode,
)

from conftest import private_context

DEADLINE = 20.0  # s: a guard against a hang, not a timing check
G = STANDARD_GRAVITY


@pytest.fixture
def rig(request):
    algorithm = getattr(request, 'param', 'washout')
    ctx = private_context()
    node = CueingNode(
        context=ctx, parameter_overrides=[Parameter('cueing.algorithm', value=algorithm)]
    )
    peer = rclpy.create_node('cueing_test_peer', context=ctx)
    got: list[JointState] = []
    peer.create_subscription(JointState, 'platform/setpoint', got.append, 100)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    executor.add_node(peer)
    yield node, peer, executor, got
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _spin(executor, seconds, tick=None, period=0.02, until=None):
    """Spin for ``seconds`` (calling ``tick`` every ``period``), or until ``until()``.

    With ``until``, ``seconds`` is only a guard against a hang: how soon a loaded
    machine delivers the first input is not the cueing's behaviour.
    """
    end = time.monotonic() + seconds
    next_tick = time.monotonic()
    while time.monotonic() < end:
        if until is not None and until():
            return
        if tick is not None and time.monotonic() >= next_tick:
            tick()
            next_tick += period
        executor.spin_once(timeout_sec=0.005)
    assert until is None, f'{until} not reached in {seconds} s'


def _imu(fx=0.0, fy=0.0, wz=0.0, fz=G):
    m = Imu()
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = fx, fy, fz
    m.angular_velocity.z = wz
    return m


def _tilt(node, message):
    return float(node.washout.kinematics.tilt(message.position[1]))


def test_publishes_named_stamped_setpoints_at_its_rate_without_input(rig):
    node, _, executor, got = rig
    _spin(executor, 1.0)
    assert len(got) > 150  # 250 Hz
    m = got[-1]
    assert list(m.name) == ['yaw', 'crank']
    assert np.allclose(m.position, [0.0, 0.0], atol=1e-12)  # neutral
    assert np.allclose(m.velocity, [0.0, 0.0], atol=1e-12)
    stamps = np.array([s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in got])
    assert np.all(np.diff(stamps) == round(node.washout.config.dt * 1e9))  # one period, ns
    # the cueing keeps up with the clock, catching up any late timer callback
    assert abs(stamps[-1] - node.get_clock().now().nanoseconds) < 50_000_000
    assert node.washout.stale


def test_setpoints_flow_while_nothing_spins_the_cueing_node():
    """The output is the node's own thread: no executor of the cueing's is ever spun here."""
    ctx = private_context()
    node = CueingNode(context=ctx)
    peer = rclpy.create_node('cueing_test_peer', context=ctx)
    got: list[JointState] = []
    peer.create_subscription(JointState, 'platform/setpoint', got.append, 100)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(peer)  # the reader only
    try:
        _spin(executor, DEADLINE, until=lambda: len(got) >= 50)
        stamps = np.array([s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in got])
        assert np.all(np.diff(stamps) == round(node.washout.config.dt * 1e9))  # none lost
        assert node.published >= len(got)
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert not node._output.thread.is_alive()  # destroy_node stopped it


@pytest.mark.parametrize('rig', ['washout', 'mpc'], indirect=True)
def test_forward_force_on_vehicle_imu_tilts_back_and_nan_is_refused(rig):
    node, peer, executor, got = rig
    pub = peer.create_publisher(Imu, 'vehicle/imu', 10)
    count = [0]

    def tick():
        count[0] += 1
        pub.publish(_imu(fx=math.nan if count[0] % 3 == 0 else 2.0))

    # leaning back, on its way
    _spin(
        executor,
        60.0,
        tick,
        until=lambda: (
            bool(got) and _tilt(node, got[-1]) < -math.radians(0.5) and node.washout.refused > 0
        ),
    )
    tilts = [_tilt(node, m) for m in got]
    assert all(math.isfinite(t) for t in tilts)
    dt = node.washout.config.dt
    rates = np.diff(tilts) / dt  # per published period (one step each)
    assert np.max(np.abs(rates)) <= node.washout.config.tilt_rate_limit * (1 + 1e-6)


def test_lower_priority_sources_drive_only_while_the_imu_is_silent(rig):
    node, peer, executor, got = rig
    accel = peer.create_publisher(AccelStamped, 'vehicle/accel', 10)
    imu = peer.create_publisher(Imu, 'vehicle/imu', 10)

    def braking():
        m = AccelStamped()
        m.accel.linear.x = -3.0  # kinematic deceleration: gravity added by the node
        accel.publish(m)

    def both():
        braking()
        imu.publish(_imu(fx=2.0))  # accelerating: the imu wins

    _spin(executor, 1.5, both)
    assert _tilt(node, got[-1]) < -math.radians(0.5)  # back: the imu's forward force
    _spin(executor, 3.0, braking)  # the imu falls silent: the accel topic takes over
    assert _tilt(node, got[-1]) > math.radians(0.5)  # braking: forward


def test_odometry_deceleration_tilts_forward(rig):
    node, peer, executor, got = rig
    odom = peer.create_publisher(Odometry, 'vehicle/odom', 10)
    start = time.monotonic()

    def decelerating():
        m = Odometry()
        t = time.monotonic() - start
        m.header.stamp.sec, m.header.stamp.nanosec = 1000 + int(t), int((t % 1.0) * 1e9)
        m.twist.twist.linear.x = 20.0 - 3.0 * t
        odom.publish(m)

    _spin(executor, 1.5, decelerating)
    assert _tilt(node, got[-1]) > math.radians(0.5)


def _set(node, executor, peer, **values):
    client = peer.create_client(SetParameters, '/cueing/set_parameters')
    assert client.wait_for_service(timeout_sec=5.0)
    request = SetParameters.Request()
    request.parameters = [
        Parameter(k.replace('__', '.'), value=v).to_parameter_msg() for k, v in values.items()
    ]
    future = client.call_async(request)
    end = time.monotonic() + DEADLINE
    while not future.done():
        assert time.monotonic() < end
        executor.spin_once(timeout_sec=0.01)
    return future.result().results


def test_parameters_are_validated_on_set_with_a_reason(rig):
    node, peer, executor, _ = rig
    [bad] = _set(node, executor, peer, cueing__tilt_rate_limit=-1.0)
    assert not bad.successful and bad.reason
    [read_only] = _set(node, executor, peer, cueing__mode='spherical')
    assert not read_only.successful
    [bad_choice] = _set(node, executor, peer, cueing__interpolation='cubic')
    assert not bad_choice.successful and 'interpolation' in bad_choice.reason
    [not_finite] = _set(node, executor, peer, cueing__yaw__gain=math.nan)
    assert not not_finite.successful
    [bad_order] = _set(node, executor, peer, cueing__tilt__order=3)
    assert not bad_order.successful
    assert node.washout.config.tilt.order == 2  # nothing changed
    assert node.washout.config.interpolation == 'linear'
    [good] = _set(node, executor, peer, cueing__tilt__gain=0.3)
    assert good.successful
    assert node.washout.config.tilt.gain == pytest.approx(0.3)
    assert node.get_parameter('cueing.tilt.gain').value == pytest.approx(0.3)


@pytest.mark.parametrize('rig', ['washout', 'mpc'], indirect=True)
def test_diagnostics_count_the_setpoints_and_the_readers_matched(rig):
    # What the demo waits on before it plays a drive: every reader of the setpoints
    # matched, as the publisher sees it. Here one reader, the peer.
    node, peer, executor, got = rig
    reports = []
    peer.create_subscription(DiagnosticArray, '/diagnostics', reports.append, 10)
    pub = peer.create_publisher(Imu, 'vehicle/imu', 10)
    _spin(executor, 2.5, tick=lambda: pub.publish(_imu(fx=1.0)))
    statuses = [s for r in reports for s in r.status if s.name == 'cueing: setpoints']
    assert len(statuses) >= 2, reports
    values = {kv.key: kv.value for kv in statuses[-1].values}
    assert values[SETPOINT_READERS] == '1'
    assert 0 < int(values['setpoints published']) <= node.published
    assert statuses[-1].message.startswith('following vehicle/imu')
    algorithm = node.washout.config.algorithm
    assert values['cueing algorithm'] == algorithm
    if algorithm == 'mpc':  # solving while the input is fresh; fallbacks counted
        solves, fallbacks = int(values[MPC_SOLVES]), int(values[MPC_FALLBACKS])
        assert 0 < solves <= node.washout.stats.solves
        assert 0 <= fallbacks <= solves
        assert (statuses[-1].level == DiagnosticStatus.WARN) == (fallbacks > 0)
    assert len(got) >= int(values['setpoints published']) - 20  # the peer heard them

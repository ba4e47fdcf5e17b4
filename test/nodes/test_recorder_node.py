"""The recorder node in-process: topics to CSV rows and a virtual bus to can.log."""

import itertools
import math
import time

import can
import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Imu, JointState

from spheroplat_ros.core.can.can_log import read_can_log
from spheroplat_ros.core.runs.run_folder import RunFolder
from spheroplat_ros.nodes.recorder_node import RecorderNode

_channels = itertools.count()
DEADLINE = 20.0  # s: a safety net against a hang, not a timing check
NEUTRAL = (0.0, 0.0, 1.82)


def _spin_until(executor, done, what) -> None:
    """Spin ``executor`` until ``done()``; fail with ``what()`` past :data:`DEADLINE`."""
    end = time.monotonic() + DEADLINE
    while not done():
        assert time.monotonic() < end, what()
        executor.spin_once(timeout_sec=0.05)


def _stamp(msg, t: float) -> None:
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = round((t - int(t)) * 1e9)


def test_every_topic_becomes_rows_and_every_frame_a_log_line(context, tmp_path):
    channel = f'recorder-test-{next(_channels)}'
    bus = can.Bus(interface='virtual', channel=channel)
    sender_bus = can.Bus(interface='virtual', channel=channel)
    folder = RunFolder(tmp_path / 'run')
    start = 1_700_000_000.0
    recorder = RecorderNode(folder, start, NEUTRAL, bus, context=context)
    talker = rclpy.create_node('recorder_test_talker', context=context)
    pubs = {
        'imu': talker.create_publisher(Imu, 'vehicle/imu', 10),
        'setpoint': talker.create_publisher(JointState, 'platform/setpoint', 10),
        'joints': talker.create_publisher(JointState, 'joint_states', 10),
        'pose': talker.create_publisher(PoseStamped, 'platform/head_pose', 10),
    }
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(recorder)
    executor.add_node(talker)
    try:
        imu = Imu()
        _stamp(imu, start + 1.5)
        imu.linear_acceleration.x, imu.linear_acceleration.z = -2.0, 9.81
        imu.angular_velocity.z = 0.3
        setpoint = JointState(name=['yaw', 'crank'], position=[0.1, -0.2], velocity=[0.5, 0.0])
        _stamp(setpoint, start + 1.6)
        # Names out of order and without velocities: columns are matched by name.
        joints = JointState(
            name=['crank', 'yaw', 'coupler', 'output_crank'], position=[-0.19, 0.09, 0.01, -0.02]
        )
        _stamp(joints, start + 1.7)
        pose = PoseStamped()
        _stamp(pose, start + 1.8)
        pose.pose.position.x, pose.pose.position.z = 0.003, 1.824
        pose.pose.orientation.w = 1.0
        frames = [
            can.Message(arbitration_id=0x181 + i, data=bytes([i] * 6), is_extended_id=False)
            for i in range(2)
        ]
        end = time.monotonic() + DEADLINE
        while min(recorder.rows.values()) < 1:
            assert time.monotonic() < end, f'rows so far: {recorder.rows}'
            for key, msg in (
                ('imu', imu),
                ('setpoint', setpoint),
                ('joints', joints),
                ('pose', pose),
            ):
                pubs[key].publish(msg)
            for frame in frames:
                sender_bus.send(frame)
            executor.spin_once(timeout_sec=0.05)
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        talker.destroy_node()
        bus.shutdown()
        sender_bus.shutdown()

    vehicle = folder.read_table('vehicle').data[0]
    np.testing.assert_allclose(vehicle, [1.5, -2.0, 0.0, 9.81, 0.0, 0.0, 0.3], atol=1e-6)
    np.testing.assert_allclose(
        folder.read_table('setpoint').data[0], [1.6, 0.1, -0.2, 0.5, 0.0], atol=1e-6
    )
    row = folder.read_table('joint_states').data[0]
    np.testing.assert_allclose(row[:5], [1.7, 0.09, -0.19, 0.01, -0.02], atol=1e-6)
    assert all(math.isnan(v) for v in row[5:])
    head = folder.read_table('head_pose')
    assert head['deviation_m'][0] == pytest.approx(math.hypot(0.003, 0.004), abs=1e-9)
    logged = read_can_log(folder.can_log)
    assert [m.arbitration_id for m in logged[:2]] == [0x181, 0x182]
    assert bytes(logged[1].data) == bytes([1] * 6)


# ------------------------------------------------------------------ best-effort inputs
#: A simulator bridge's IMU: sensor data QoS (best effort), from a process of its own.
_BEST_EFFORT_IMU = """
import sys, time
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu
rclpy.init()
node = rclpy.create_node('best_effort_imu')
publisher = node.create_publisher(Imu, 'vehicle/imu', qos_profile_sensor_data)
end = time.monotonic() + float(sys.argv[1])
i = 0
while time.monotonic() < end:
    message = Imu()
    message.header.stamp.sec = 1_700_000_010
    message.linear_acceleration.x = float(i)
    message.linear_acceleration.z = 9.81
    publisher.publish(message)
    i += 1
    time.sleep(0.01)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_best_effort_imu_publisher_in_another_process_is_recorded(context, tmp_path, ros_env):
    # A RELIABLE subscription never matches a BEST_EFFORT publisher (DDS's request/offer
    # rule): the recorder got nothing from a simulator bridge's IMU before.
    import subprocess
    import sys

    folder = RunFolder(tmp_path / 'run')
    recorder = RecorderNode(folder, 1_700_000_000.0, NEUTRAL, None, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(recorder)
    env = {**ros_env, 'ROS_DOMAIN_ID': str(context.get_domain_id())}
    talker = subprocess.Popen(
        [sys.executable, '-c', _BEST_EFFORT_IMU, str(DEADLINE)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:

        def twenty_rows() -> bool:
            assert talker.poll() is None, talker.stdout.read()
            return recorder.rows['vehicle'] >= 20

        _spin_until(executor, twenty_rows, lambda: f'rows so far: {recorder.rows}')
    finally:
        talker.kill()
        talker.wait()
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
    vehicle = folder.read_table('vehicle')
    assert np.all(vehicle['time_s'] == pytest.approx(10.0))
    assert np.all(vehicle['specific_force_z_mps2'] == pytest.approx(9.81))
    forces = vehicle['specific_force_x_mps2']
    assert np.all(np.diff(forces) >= 1)  # in order, the talker's counter
    recorded = [m.linear_acceleration.x for m in _decoded(folder)['/vehicle/imu']]
    assert recorded == forces.tolist()


def _decoded_records(path):
    """(channel, message record, decoded message) of an MCAP file, by Foxglove's decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(c, m, d) for _, c, m, d in reader.iter_decoded_messages()]


def _decoded(folder):
    """The decoded messages of a run folder's recording.mcap, per topic."""
    topics = {}
    for channel, _, message in _decoded_records(folder.file('recording.mcap')):
        topics.setdefault(channel.topic, []).append(message)
    return topics


# ------------------------------------------------------------------ the MCAP file
def _messages_of_every_topic(start: float):
    """One message per recorded topic, each with values a reader must give back."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import AccelStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64
    from visualization_msgs.msg import Marker, MarkerArray

    imu = Imu()
    _stamp(imu, start + 1.5)
    imu.linear_acceleration.x, imu.linear_acceleration.z = -2.0, 9.81
    imu.angular_velocity.z = 0.3
    accel = AccelStamped()
    _stamp(accel, start + 1.51)
    accel.accel.linear.y = 0.75
    odom = Odometry()
    _stamp(odom, start + 1.52)
    odom.child_frame_id = 'base_link'
    odom.twist.twist.linear.x = 12.5
    setpoint = JointState(name=['yaw', 'crank'], position=[0.1, -0.2], velocity=[0.5, 0.0])
    _stamp(setpoint, start + 1.6)
    joints = JointState(
        name=['yaw', 'crank', 'coupler', 'output_crank'], position=[0.09, -0.19, 0.01, -0.02]
    )
    _stamp(joints, start + 1.7)
    pose = PoseStamped()
    _stamp(pose, start + 1.8)
    pose.header.frame_id = 'base_link'
    pose.pose.position.x, pose.pose.position.z = 0.003, 1.824
    pose.pose.orientation.w = 1.0
    marker = Marker(ns='head', id=3, type=Marker.SPHERE)
    marker.scale.x = 0.02
    marker.color.a = 1.0
    diagnostics = DiagnosticArray(
        status=[
            DiagnosticStatus(
                level=DiagnosticStatus.WARN,
                name='recorder test: status',
                values=[KeyValue(key='faults', value='-')],
            )
        ]
    )
    _stamp(diagnostics, start + 1.9)
    return {
        'vehicle/imu': imu,
        'vehicle/accel': accel,
        'vehicle/odom': odom,
        'platform/setpoint': setpoint,
        'joint_states': joints,
        'platform/head_pose': pose,
        'platform/head_deviation': Float64(data=0.005),
        'platform/markers': MarkerArray(markers=[marker]),
        '/diagnostics': diagnostics,
    }


def test_the_mcap_file_holds_every_topic_as_foreign_readers_decode_it(context, tmp_path):
    from mcap.reader import make_reader
    from rclpy.qos import qos_profile_sensor_data
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from spheroplat_ros.nodes.recorder_node import INPUT_QOS, RECORDED_TOPICS

    start = 1_700_000_000.0
    folder = RunFolder(tmp_path / 'run')
    recorder = RecorderNode(folder, start, NEUTRAL, None, context=context)
    talker = rclpy.create_node('recorder_test_talker', context=context)
    messages = _messages_of_every_topic(start)
    qos = {spec.topic: spec.qos for spec in RECORDED_TOPICS}
    pubs = {
        topic: talker.create_publisher(
            type(message),
            topic,
            qos_profile_sensor_data if qos[topic] is INPUT_QOS else 10,
        )
        for topic, message in messages.items()
    }
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(recorder)
    executor.add_node(talker)
    sent_after_ns = time.time_ns()
    try:
        end = time.monotonic() + DEADLINE
        # Each message once, after its subscription matched: the file then holds it once.
        pending = dict(messages)
        while pending:
            assert time.monotonic() < end, f'not matched: {sorted(pending)}'
            for topic in list(pending):
                if pubs[topic].get_subscription_count() >= 1:
                    pubs[topic].publish(pending.pop(topic))
            executor.spin_once(timeout_sec=0.05)
        talker.get_logger().warning('a line for /rosout')
        _spin_until(
            executor,
            lambda: min(recorder.mcap_messages.values()) >= 1,
            lambda: f'recorded so far: {recorder.mcap_messages}',
        )
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        talker.destroy_node()
    path = folder.file('recording.mcap')
    topics = {'/' + t.lstrip('/') for t in messages} | {'/rosout'}

    # The file as a ROS 2 recording: profile, schemas with their encodings, channels.
    with path.open('rb') as stream:
        reader = make_reader(stream)
        header, summary = reader.get_header(), reader.get_summary()
    assert header.profile == 'ros2'
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == topics
    for channel in channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == 'cdr'
        assert schema.encoding == 'ros2msg'
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
    assert summary.schemas[channels['/vehicle/imu'].schema_id].name == 'sensor_msgs/msg/Imu'
    assert summary.statistics.channel_message_counts == {
        c.id: recorder.mcap_messages[c.topic] for c in channels.values()
    }

    # Foxglove's own decoder (mcap_ros2, from the schemas in the file).
    decoded = {}
    for channel, record, message in _decoded_records(path):
        decoded.setdefault(channel.topic, []).append(message)
        assert sent_after_ns <= record.log_time <= time.time_ns()
        assert sent_after_ns <= record.publish_time <= record.log_time
    assert set(decoded) == topics
    imu = decoded['/vehicle/imu'][0]
    assert (imu.linear_acceleration.x, imu.linear_acceleration.z) == (-2.0, 9.81)
    assert imu.header.stamp.sec == int(start) + 1
    assert decoded['/vehicle/accel'][0].accel.linear.y == 0.75
    odom = decoded['/vehicle/odom'][0]
    assert (odom.child_frame_id, odom.twist.twist.linear.x) == ('base_link', 12.5)
    assert list(decoded['/platform/setpoint'][0].position) == [0.1, -0.2]
    assert decoded['/platform/head_pose'][0].header.frame_id == 'base_link'
    assert decoded['/platform/head_deviation'][0].data == 0.005
    marker = decoded['/platform/markers'][0].markers[0]
    assert (marker.ns, marker.id, marker.scale.x) == ('head', 3, 0.02)
    status = decoded['/diagnostics'][0].status[0]
    assert (status.name, status.level, status.values[0].value) == (
        'recorder test: status',
        1,  # DiagnosticStatus.WARN, a byte: mcap_ros2 gives it as an int
        '-',
    )
    assert any(r.msg == 'a line for /rosout' for r in decoded['/rosout'])

    # rosbags, with no types of its own: it builds its decoders from the file's schemas.
    empty = get_typestore(Stores.EMPTY)
    with AnyReader([path], default_typestore=empty) as bag:
        assert {c.topic for c in bag.connections} == topics
        by_topic = {}
        for connection, timestamp, raw in bag.messages():
            by_topic.setdefault(connection.topic, []).append(
                (timestamp, bag.deserialize(raw, connection.msgtype))
            )
    assert by_topic['/joint_states'][0][1].position.tolist() == [0.09, -0.19, 0.01, -0.02]
    assert by_topic['/diagnostics'][0][1].status[0].values[0].key == 'faults'
    assert {t: len(v) for t, v in by_topic.items()} == {t: len(v) for t, v in decoded.items()}

    # The CSV rows are the same messages.
    np.testing.assert_allclose(
        folder.read_table('vehicle').data[0], [1.5, -2.0, 0.0, 9.81, 0.0, 0.0, 0.3], atol=1e-9
    )
    np.testing.assert_allclose(
        folder.read_table('joint_states').data[0][:5], [1.7, 0.09, -0.19, 0.01, -0.02], atol=1e-9
    )


def _wait_for_match(publisher) -> None:
    end = time.monotonic() + DEADLINE
    while publisher.get_subscription_count() == 0:  # matching is DDS's, no spin needed
        assert time.monotonic() < end, 'the recorder never matched the talker'
        time.sleep(0.05)


def test_a_stopped_recorder_drains_what_is_queued_for_it_then_returns(context, tmp_path):
    """The messages DDS delivered before the stop are recorded, none left in the queues."""
    from spheroplat_ros.cli.record import drain

    folder = RunFolder(tmp_path / 'run')
    recorder = RecorderNode(folder, 0.0, NEUTRAL, None, context=context)
    talker = rclpy.create_node('recorder_drain_talker', context=context)
    publisher = talker.create_publisher(JointState, 'platform/setpoint', 1000)
    try:  # nothing is spun: spheroplat record takes the queues itself
        _wait_for_match(publisher)
        count = 300
        for k in range(count):
            message = JointState(name=['yaw', 'crank'], position=[0.001 * k, 0.0])
            _stamp(message, 1.0 + 0.004 * k)
            publisher.publish(message)
        time.sleep(1.0)  # DDS's own threads queue them for the recorder meanwhile
        taken = drain(recorder, DEADLINE)  # all topics: /rosout, /diagnostics too
        assert recorder.rows['setpoint'] == count and taken >= count
        assert recorder.take_queued() == 0  # nothing left behind
    finally:
        recorder.close()
        recorder.destroy_node()
        talker.destroy_node()
    # In the order published, each value where it was sent.
    table = folder.read_table('setpoint')
    np.testing.assert_allclose(table['time_s'], 1.0 + 0.004 * np.arange(count), atol=1e-6)
    np.testing.assert_allclose(table.data[:, 1], 0.001 * np.arange(count), atol=1e-12)


def test_a_pass_over_the_queues_records_what_the_executor_would(context, tmp_path):
    """take_queued and an executor's callbacks write the same rows and MCAP messages."""
    from mcap.reader import make_reader

    def record(name: str, spin: bool) -> tuple[np.ndarray, dict[str, int]]:
        folder = RunFolder(tmp_path / name)
        recorder = RecorderNode(folder, 0.0, NEUTRAL, None, context=context)
        talker = rclpy.create_node(f'recorder_pass_talker_{name}', context=context)
        publisher = talker.create_publisher(JointState, 'joint_states', 1000)
        executor = SingleThreadedExecutor(context=context)
        if spin:
            executor.add_node(recorder)
        try:
            _wait_for_match(publisher)
            for k in range(200):
                message = JointState(
                    name=['yaw', 'crank', 'coupler', 'output_crank'],
                    position=[0.01 * k, -0.002 * k, 0.0, 0.003 * k],
                )
                _stamp(message, 2.0 + 0.004 * k)
                publisher.publish(message)
            end = time.monotonic() + DEADLINE
            while recorder.rows['joint_states'] < 200:
                assert time.monotonic() < end, f'rows so far: {recorder.rows}'
                if spin:
                    executor.spin_once(timeout_sec=0.05)
                else:
                    recorder.take_queued()
                    time.sleep(0.01)
            messages = recorder.mcap_messages
        finally:
            recorder.close()
            executor.shutdown()
            recorder.destroy_node()
            talker.destroy_node()
        with folder.file('recording.mcap').open('rb') as stream:
            summary = make_reader(stream).get_summary()
        assert summary is not None
        counts = summary.statistics.channel_message_counts
        assert sum(counts.values()) == sum(messages.values())
        return folder.read_table('joint_states').data, messages

    spun, spun_messages = record('spun', spin=True)
    taken, taken_messages = record('taken', spin=False)
    assert spun.shape == (200, 9)
    np.testing.assert_array_equal(taken, spun)
    assert taken_messages['/joint_states'] == spun_messages['/joint_states'] == 200

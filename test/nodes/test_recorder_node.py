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

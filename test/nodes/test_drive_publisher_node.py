"""The built-in drive publisher: every sample on vehicle/imu, in order, stamped at its time."""

import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Imu

from spheroplat_ros.core.runs.manoeuvres import braking_stop
from spheroplat_ros.nodes.drive_publisher_node import DrivePublisherNode

DEADLINE = 20.0  # s: a safety net against a hang, not a timing check


def test_publishes_every_sample_as_rep145_imu(context):
    motion = braking_stop()
    keep = motion.time <= 0.3
    t, f, w = motion.time[keep], motion.specific_force[keep], motion.angular_velocity[keep]
    start = time.time() + 0.1
    node = DrivePublisherNode(t, f, w, start_time_unix_s=start, context=context)
    listener = rclpy.create_node('drive_listener', context=context)
    got: list[Imu] = []
    listener.create_subscription(Imu, 'vehicle/imu', got.append, 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(listener)
    try:
        end = time.monotonic() + DEADLINE
        while len(got) < t.size:
            assert time.monotonic() < end, f'{len(got)} of {t.size} samples'
            executor.spin_once(timeout_sec=0.02)
    finally:
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()
    assert node.finished and node.published == t.size
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got])
    np.testing.assert_allclose(stamps - start, t, atol=1e-6)
    force = np.array(
        [[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in got]
    )
    np.testing.assert_allclose(force, f, atol=1e-9)
    assert force[0, 2] == pytest.approx(9.81, abs=0.05)  # gravity included, z up
    assert all(m.orientation_covariance[0] == -1.0 for m in got)


def test_a_drive_without_increasing_times_is_refused(context):
    with pytest.raises(ValueError):
        DrivePublisherNode([0.0, 0.0], np.zeros((2, 3)), np.zeros((2, 3)), context=context)

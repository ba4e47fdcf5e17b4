"""The recorder: the ROS side of a run to CSV, and the CAN bus to a candump log.

Subscribes

* ``vehicle/imu`` (sensor_msgs/Imu) -> ``vehicle.csv`` (specific force, angular velocity);
* ``platform/setpoint`` (sensor_msgs/JointState, ``yaw``, ``crank``) -> ``setpoint.csv``;
* ``joint_states`` (sensor_msgs/JointState) -> ``joint_states.csv``;
* ``platform/head_pose`` (geometry_msgs/PoseStamped) -> ``head_pose.csv``, with the head's
  distance from its neutral point (m) computed from the pose;

and, given a bus of its own on the platform's CAN channel, writes every frame to
``can.log`` (:class:`spheroplat_ros.core.can.can_log.CanLogRecorder`). Times in the CSVs are
the messages' header stamps (the receive time where a stamp is zero) minus the run's
start, ``start_time_unix_s`` (s). Used in-process by ``spheroplat demo`` and standalone
by ``spheroplat record``; the callbacks only turn a message into a row.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import can
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu, JointState

from spheroplat_ros.core.can.can_log import CanLogRecorder
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS, JOINT_NAMES
from spheroplat_ros.core.runs.run_folder import RunFolder, TableWriter
from spheroplat_ros.nodes import logging_bridge

#: Deep queues: the recorder must not drop rows while the executor is busy elsewhere
#: (80 s of a 250 Hz topic; the one-process demo's executor runs seconds behind).
_QOS = QoSProfile(depth=20000)


def _joint_values(message: JointState, names: Sequence[str]) -> list[float]:
    """Positions then velocities of ``names`` in ``message``; NaN for those it lacks."""
    index = {name: i for i, name in enumerate(message.name)}

    def pick(values: Sequence[float], name: str) -> float:
        i = index.get(name)
        return float(values[i]) if i is not None and i < len(values) else math.nan

    return [pick(message.position, n) for n in names] + [pick(message.velocity, n) for n in names]


class RecorderNode(Node):
    """Writes the run's topics into ``folder``; ``bus`` (optional) is logged to can.log.

    ``neutral_head_m`` is the head centre at the neutral pose in base_link (m), from
    :meth:`PlatformKinematics.neutral_head_position`, for the deviation column.
    """

    def __init__(
        self,
        folder: RunFolder,
        start_time_unix_s: float,
        neutral_head_m: Sequence[float],
        bus: can.BusABC | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__('recorder', **kwargs)
        logging_bridge.install(self, 'spheroplat_ros.core.can.can_log')
        self.folder = folder
        self.start_time_unix_s = start_time_unix_s
        self._neutral = tuple(float(v) for v in neutral_head_m)
        self._writers: dict[str, TableWriter] = {
            name: folder.table_writer(name)
            for name in ('vehicle', 'setpoint', 'joint_states', 'head_pose')
        }
        self.can_recorder = CanLogRecorder(bus, folder.can_log) if bus is not None else None
        self.create_subscription(Imu, 'vehicle/imu', self._on_imu, _QOS)
        self.create_subscription(JointState, 'platform/setpoint', self._on_setpoint, _QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joint_states, _QOS)
        self.create_subscription(PoseStamped, 'platform/head_pose', self._on_head_pose, _QOS)
        self._closed = False
        self._last_joints: dict[str, float] = {}

    def _time_s(self, stamp: Any) -> float:
        seconds = stamp.sec + stamp.nanosec * 1e-9
        if seconds == 0.0:
            seconds = self.get_clock().now().nanoseconds * 1e-9
        return seconds - self.start_time_unix_s

    def _on_imu(self, message: Imu) -> None:
        f, w = message.linear_acceleration, message.angular_velocity
        self._writers['vehicle'].write_row(
            [self._time_s(message.header.stamp), f.x, f.y, f.z, w.x, w.y, w.z]
        )

    def _on_setpoint(self, message: JointState) -> None:
        self._writers['setpoint'].write_row(
            [self._time_s(message.header.stamp), *_joint_values(message, ACTIVE_JOINTS)]
        )

    def _on_joint_states(self, message: JointState) -> None:
        values = _joint_values(message, JOINT_NAMES)
        self._last_joints = dict(zip(JOINT_NAMES, values, strict=False))
        self._writers['joint_states'].write_row([self._time_s(message.header.stamp), *values])

    def last_joint_position(self, joint: str) -> float:
        """Return the last measured position (rad) of ``joint``; NaN before the first."""
        return self._last_joints.get(joint, math.nan)

    def _on_head_pose(self, message: PoseStamped) -> None:
        p, q = message.pose.position, message.pose.orientation
        nx, ny, nz = self._neutral
        deviation = math.sqrt((p.x - nx) ** 2 + (p.y - ny) ** 2 + (p.z - nz) ** 2)
        self._writers['head_pose'].write_row(
            [self._time_s(message.header.stamp), p.x, p.y, p.z, q.x, q.y, q.z, q.w, deviation]
        )

    @property
    def rows(self) -> dict[str, int]:
        """Rows written so far per table, and CAN frames logged (``can_frames``)."""
        counts = {name: writer.rows for name, writer in self._writers.items()}
        if self.can_recorder is not None:
            counts['can_frames'] = self.can_recorder.frames
        return counts

    def close(self) -> None:
        """Stop logging the bus and close every file (idempotent); the bus stays open."""
        if self._closed:
            return
        self._closed = True
        if self.can_recorder is not None:
            self.can_recorder.stop()
        for writer in self._writers.values():
            writer.close()

    def destroy_node(self) -> None:
        """Close the files, then the node."""
        self.close()
        logging_bridge.remove(self)
        super().destroy_node()

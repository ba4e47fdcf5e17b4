"""The recorder: the ROS side of a run to MCAP and CSV, and the CAN bus to a candump log.

Every topic of the chain (:data:`RECORDED_TOPICS`: the vehicle inputs, the setpoints,
joint states, head pose and deviation, the markers, ``/diagnostics`` and ``/rosout``)
goes into ``recording.mcap`` as it came off the wire, CDR bytes with the complete
message definitions (:mod:`spheroplat_ros.core.runs.mcap_log`), for Foxglove,
PlotJuggler and ``ros2 bag``. Four of them also become CSV tables:

* ``vehicle/imu`` (sensor_msgs/Imu) -> ``vehicle.csv`` (specific force, angular velocity);
* ``platform/setpoint`` (sensor_msgs/JointState, ``yaw``, ``crank``) -> ``setpoint.csv``;
* ``joint_states`` (sensor_msgs/JointState) -> ``joint_states.csv``;
* ``platform/head_pose`` (geometry_msgs/PoseStamped) -> ``head_pose.csv``, with the head's
  distance from its neutral point (m) computed from the pose;

The vehicle inputs are subscribed best effort (:data:`INPUT_QOS`), as the cueing
subscribes them: a simulator bridge publishes sensor data best effort, and a reliable
subscription never matches such a publisher. The chain's own topics are published
reliably and subscribed best effort (:data:`CHAIN_QOS` says why: a reliable recorder
that fell behind stalled); ``/rosout`` transient local (:data:`ROSOUT_QOS`), so that a
node's start-up lines, logged before the recorder joined, are recorded too. No
publisher waits for the recorder: each keeps a bounded history (KEEP_LAST), and in the
demo the recorder is a process of its own.

And, given a bus of its own on the platform's CAN channel, writes every frame to
``can.log`` (:class:`spheroplat_ros.core.can.can_log.CanLogRecorder`). Times in the CSVs are
the messages' header stamps (the receive time where a stamp is zero) minus the run's
start, ``start_time_unix_s`` (s). Used in-process by ``spheroplat demo`` (spun by its
executor, a callback a message) and standalone by ``spheroplat record``, which spins no
executor: it takes every queued message in one pass each turn (:meth:`RecorderNode.take_queued`).
The callbacks only turn a message into a row.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import can
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray

from spheroplat_ros.core.can.can_log import CanLogRecorder
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS, JOINT_NAMES
from spheroplat_ros.core.runs.mcap_log import McapLog, RecordedTopic, share_folders
from spheroplat_ros.core.runs.run_folder import RunFolder, TableWriter
from spheroplat_ros.nodes import logging_bridge

#: Deep queues: the recorder must not drop messages while the executor is busy elsewhere
#: (80 s of a 250 Hz topic; the one-process demo's executor runs seconds behind).
_DEPTH = 20000
#: The chain's own topics: best effort, although their publishers offer reliable. The
#: recorder only watches; as a reliable reader that fell behind beside a busy loop, it
#: received nothing more of platform/setpoint and joint_states for the rest of the run
#: (the last 17 to 20 s of the 60 s demo, in 2 of 2 loaded benches), while the
#: best-effort vehicle inputs kept arriving. A best-effort reader never stalls and never
#: asks the cueing's or the state node's writer to repeat; what it loses shows as holes
#: in the tables, which ``bench/bench_chain.py`` counts.
CHAIN_QOS = QoSProfile(
    depth=_DEPTH,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: ``/rosout``: transient local, as every logger publishes it (rcl's rosout QoS), so that
#: the lines a node logged before the recorder joined (its start-up) are recorded too.
ROSOUT_QOS = QoSProfile(
    depth=_DEPTH,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: The vehicle inputs: best effort, which matches a best-effort (sensor data) publisher
#: and a reliable one alike (a reliable subscription matches only reliable publishers).
INPUT_QOS = QoSProfile(
    depth=_DEPTH,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)

#: The MCAP file of a run folder.
MCAP_FILE = 'recording.mcap'
#: s between two reports of the recorder on /diagnostics (``recorder: recording``).
DIAGNOSTICS_PERIOD_S = 1.0
#: Messages :meth:`RecorderNode.take_queued` takes from one subscription in one pass at
#: most, so that one busy topic cannot hold a pass forever (a queue holds ``_DEPTH``).
TAKE_BATCH_LIMIT = 2000


@dataclass(frozen=True)
class TopicSpec:
    """One topic the recorder subscribes: name (relative to the node), type, QoS, CSV table."""

    topic: str
    message_type: Any
    qos: QoSProfile
    table: str | None = None  #: the CSV table its messages become rows of, if any


#: Every topic of the chain, in the order of docs/architecture.md.
RECORDED_TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec('vehicle/imu', Imu, INPUT_QOS, 'vehicle'),
    TopicSpec('vehicle/accel', AccelStamped, INPUT_QOS),
    TopicSpec('vehicle/odom', Odometry, INPUT_QOS),
    TopicSpec('platform/setpoint', JointState, CHAIN_QOS, 'setpoint'),
    TopicSpec('joint_states', JointState, CHAIN_QOS, 'joint_states'),
    TopicSpec('platform/head_pose', PoseStamped, CHAIN_QOS, 'head_pose'),
    TopicSpec('platform/head_deviation', Float64, CHAIN_QOS),
    TopicSpec('platform/markers', MarkerArray, CHAIN_QOS),
    TopicSpec('/diagnostics', DiagnosticArray, CHAIN_QOS),
    TopicSpec('/rosout', Log, ROSOUT_QOS),
)


def type_name(message_type: Any) -> str:
    """Return ``package/msg/Type`` of a generated message class.

    >>> type_name(Imu)
    'sensor_msgs/msg/Imu'
    """
    return f'{message_type.__module__.split(".")[0]}/msg/{message_type.__name__}'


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
        self._closed = False
        self._last_joints: dict[str, float] = {}
        rows: dict[str, Callable[[Any], None]] = {
            'vehicle': self._on_imu,
            'setpoint': self._on_setpoint,
            'joint_states': self._on_joint_states,
            'head_pose': self._on_head_pose,
        }
        # Raw subscriptions: the CDR bytes go into the MCAP file untouched; the CSV
        # topics' messages are decoded once for their rows.
        self._takers: list[tuple[Any, Callable[[bytes, dict[str, int]], None]]] = []
        subscriptions = [
            self.create_subscription(
                spec.message_type,
                spec.topic,
                # rclpy hands a callback of two parameters the message info too.
                cast(Any, self._recorder_callback(spec, rows.get(spec.table or ''))),
                spec.qos,
                raw=True,
            )
            for spec in RECORDED_TOPICS
        ]
        self.mcap = McapLog(
            folder.file(MCAP_FILE),
            [
                RecordedTopic(sub.topic_name, type_name(spec.message_type))
                for sub, spec in zip(subscriptions, RECORDED_TOPICS, strict=True)
            ],
            share_folders(),
        )
        self._mcap_topic = {
            spec.topic: sub.topic_name
            for sub, spec in zip(subscriptions, RECORDED_TOPICS, strict=True)
        }
        self.can_recorder = CanLogRecorder(bus, folder.can_log) if bus is not None else None
        self._takers = [(sub, sub.callback) for sub in subscriptions]
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)

    def take_queued(self) -> int:
        """Record every message queued on the subscriptions now, without an executor.

        Returns how many were taken. Each message goes through the callback an executor
        would have run (``rcl_take`` through the subscription's handle, as rclpy's
        executor takes it). Profiled with the chain's five 250 Hz topics, the recorder
        spent 70 % of its time in rclpy's executor building and waiting on its wait set,
        once or twice a message; a pass every few milliseconds takes them all in one go.
        Not for a node an executor spins too (it would take the same queues).
        """
        taken = 0
        for subscription, on_message in self._takers:
            if self._closed:
                break
            with subscription.handle:
                for _ in range(TAKE_BATCH_LIMIT):
                    message = subscription.handle.take_message(subscription.msg_type, True)
                    if message is None:
                        break
                    on_message(*message)
                    taken += 1
        return taken

    def publish_diagnostics(self) -> None:
        """Report what has been recorded: messages per topic, rows, CAN frames."""
        if self._closed:
            return
        status = DiagnosticStatus(
            name=f'{self.get_name()}: recording',
            hardware_id=str(self.folder.path),
            level=DiagnosticStatus.OK,
            message=f'recording into {self.folder.path}',
        )
        status.values = [
            KeyValue(key=f'{topic} messages', value=str(count))
            for topic, count in self.mcap.messages.items()
        ] + [KeyValue(key=f'{name} rows', value=str(count)) for name, count in self.rows.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def _recorder_callback(
        self, spec: TopicSpec, row: Callable[[Any], None] | None
    ) -> Callable[[bytes, dict[str, int]], None]:
        """Return the callback of ``spec``'s raw subscription: the MCAP message, then the row."""

        def on_message(cdr: bytes, info: dict[str, int]) -> None:
            if self._closed:
                return
            received = int(info.get('received_timestamp', 0)) or self.get_clock().now().nanoseconds
            sent = int(info.get('source_timestamp', 0)) or received
            self.mcap.write(self._mcap_topic[spec.topic], cdr, received, sent)
            if row is not None:
                row(deserialize_message(cdr, spec.message_type))

        return on_message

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

    @property
    def mcap_messages(self) -> dict[str, int]:
        """Messages written into the MCAP file so far, per full topic name."""
        return dict(self.mcap.messages)

    def close(self) -> None:
        """Stop logging the bus and close every file (idempotent); the bus stays open."""
        if self._closed:
            return
        self._closed = True
        if self.can_recorder is not None:
            self.can_recorder.stop()
        for writer in self._writers.values():
            writer.close()
        self.mcap.close()

    def destroy_node(self) -> None:
        """Close the files, then the node."""
        self.close()
        logging_bridge.remove(self)
        super().destroy_node()

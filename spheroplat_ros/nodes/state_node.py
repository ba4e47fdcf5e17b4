"""``ros2 run spheroplat_ros state``: what the platform really does, from the CAN bus.

Listens to the drives' TPDO1 (statusword, position actual) on the bus named by the
``can.interface`` and ``can.channel`` parameters, decodes them with the driver's
scaling (``drives.*``) and publishes:

* ``joint_states`` (sensor_msgs/JointState): ``yaw``, ``crank``, ``coupler``,
  ``output_crank``; positions (rad) and velocities (rad/s), for robot_state_publisher
  and the URDF of :mod:`spheroplat_ros.core.motion.urdf_model`;
* ``platform/head_pose`` (geometry_msgs/PoseStamped, frame ``state.frame_id``, default
  base_link): the operator's head centre (m) and the chair's orientation;
* ``platform/head_deviation`` (std_msgs/Float64): distance (m) of the head centre from
  its neutral point. Whether it is inside ``limits.head_radius`` is the level of the
  ``state: head sphere`` status on ``/diagnostics`` (OK inside, WARN
  outside) and the colour of the head-sphere marker (green / red);
* ``platform/markers`` (visualization_msgs/MarkerArray): turntable, posts, the four
  links, chair, operator, the head-centre r-sphere and a trail of the head;
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, every ``state.diagnostic_period``
  s): the drives' power and NMT states, the frame counts, and the frames on a drive's
  identifier that were refused (wrong length), which are counted, never trusted.

It needs no driver on the bus (a replayed log works), and ignores traffic it does not
know (:mod:`spheroplat_ros.core.state.platform_state`).

Joint states, head pose and head deviation are published once per drive cycle, for
every cycle the bus carried and in its order (or every ``state.cycles_per_publish``-th,
counted from the first): a cycle closes when both drives have sent their TPDO1 after a
SYNC (or, a drive silent, at the next SYNC). Each message is stamped with the time its
cycle's newest TPDO1 reached the bus (the bus's timestamp, when the node's clock is the
system's and the timestamp is plausible; else the node's time when the cycle closed).
The markers, which are for looking at, follow the newest state at ``state.marker_rate``.

Threads: a receive thread of its own
(:class:`~spheroplat_ros.core.can.receive_thread.ReceiveThread`,
SCHED_FIFO ``rt.priority`` where the OS permits). It feeds the tracker under a
lock and, when a cycle closed, queues it with its stamp and wakes the executor through a
guard condition; it publishes nothing. The executor drains the queue (publishing every
queued cycle, so its own latency never loses one; ``state.cycle_backlog`` cycles at most,
the overflow counted on ``/diagnostics``) and runs the marker and diagnostic timers, all
in one mutually exclusive callback group so that they never overlap, which a
single-threaded executor (``rclpy.spin``) already guarantees; the group keeps that true
should the node be spun by a multi-threaded executor. The lock is held only to feed a
frame or to take a snapshot, never while publishing. rclpy's EventsExecutor does not
serve guard conditions, so it cannot run this node (docs/state.md).
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

import can
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64
from visualization_msgs.msg import Marker, MarkerArray

from spheroplat_ros.core.can.can_bus import CAN_BUS_PARAMETERS, open_bus
from spheroplat_ros.core.can.canopen_ids import DRIVE_NODE_ID_PARAMETERS
from spheroplat_ros.core.can.frame_time import arrival_time
from spheroplat_ros.core.can.receive_thread import ReceiveThread
from spheroplat_ros.core.motion.joint_scaling import SCALING_PARAMETERS
from spheroplat_ros.core.motion.kinematics import GEOMETRY_PARAMETERS, LinkageError
from spheroplat_ros.core.motion.limits import HEAD_SPHERE_PARAMETERS
from spheroplat_ros.core.motion.platform_markers import (
    BodyDimensions,
    HeadTrail,
    MarkerSpec,
    Shape,
    platform_markers,
)
from spheroplat_ros.core.parameters import by_name, expand
from spheroplat_ros.core.realtime import (
    MONITOR_EXECUTOR_PRIORITY,
    RT_PARAMETERS,
    data_path_priority,
)
from spheroplat_ros.core.state.platform_state import (
    ACTIVE_JOINTS,
    STATE_PARAMETERS,
    CycleSample,
    PlatformState,
    PlatformStateTracker,
)
from spheroplat_ros.nodes import logging_bridge
from spheroplat_ros.nodes.parameters import check, declare, guard_parameter_services
from spheroplat_ros.nodes.realtime_log import (
    claim_process_priority,
    log_grant,
    publish_asynchronously,
)
from spheroplat_ros.nodes.shutdown import (
    init_node_process,
    quiet_at_shutdown,
    spin_until_shutdown,
    wake_for_signals,
)

#: History depth of the per-cycle topics (0.4 s of cycles at 4 ms).
_CYCLE_DEPTH = 100
#: Parameters the node reads, by name (values: config/platform.yaml). The head radius and
#: the trail length may change at run time.
PARAMETERS = by_name(
    (
        *GEOMETRY_PARAMETERS,
        *HEAD_SPHERE_PARAMETERS,
        *expand((*SCALING_PARAMETERS, *DRIVE_NODE_ID_PARAMETERS), ACTIVE_JOINTS),
        *CAN_BUS_PARAMETERS,
        *STATE_PARAMETERS,
        *RT_PARAMETERS,
    )
)

#: The /diagnostics key of how many readers the joint_states publisher has matched (a
#: recorder started first knows from it when it will hear every cycle).
JOINT_STATE_READERS = 'joint_states readers'

_SHAPES = {
    Shape.CUBE: Marker.CUBE,
    Shape.SPHERE: Marker.SPHERE,
    Shape.CYLINDER: Marker.CYLINDER,
    Shape.LINE_STRIP: Marker.LINE_STRIP,
}


class StateNode(Node):
    """Publishes the platform's measured state; ``bus`` may be injected (tests)."""

    def __init__(self, bus: can.BusABC | None = None, **kwargs: Any) -> None:
        super().__init__('state', **kwargs)
        guard_parameter_services(self)  # a request of no known type: refused, not a crash
        logging_bridge.install(self, 'spheroplat_ros.core.state')
        self.add_on_set_parameters_callback(self._validate_parameters)
        params = declare(self, PARAMETERS.values())

        self._lock = threading.Lock()
        self._tracker = PlatformStateTracker.from_parameters(params)
        self._dims = BodyDimensions.from_geometry(self._tracker.kinematics.geometry)
        self._trail = HeadTrail(int(params['state.trail_length']))
        self._frame_id = str(params['state.frame_id'])
        # Closed cycles and their stamps, from the receive thread to the executor.
        self._outbox: deque[tuple[Time, CycleSample]] = deque()
        self._backlog = int(params['state.cycle_backlog'])
        self._cycles_per_publish = int(params['state.cycles_per_publish'])
        self._cycles_taken = 0  # cycles closed since the start, published or skipped
        self._cycles_dropped = 0
        self._cycles_published = 0
        self._latest: PlatformState | None = None  # newest state published
        self._latest_marked: PlatformState | None = None  # ... and drawn as markers
        self._malformed_reported = 0
        self._dropped_reported = 0
        self._linkage_error = ''

        # Every cycle is published, a burst of them after an executor stall: a history
        # deep enough that a reliable reader gets them all.
        self._joint_pub = self.create_publisher(JointState, 'joint_states', _CYCLE_DEPTH)
        self._pose_pub = self.create_publisher(PoseStamped, 'platform/head_pose', _CYCLE_DEPTH)
        self._deviation_pub = self.create_publisher(
            Float64, 'platform/head_deviation', _CYCLE_DEPTH
        )
        self._marker_pub = self.create_publisher(MarkerArray, 'platform/markers', 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)

        group = MutuallyExclusiveCallbackGroup()
        self._wake = self.create_guard_condition(self._publish_cycles, callback_group=group)
        self.create_timer(
            1.0 / float(params['state.marker_rate']), self._publish_markers, callback_group=group
        )
        self.create_timer(
            float(params['state.diagnostic_period']),
            self._publish_diagnostics,
            callback_group=group,
        )

        self._owns_bus = bus is None
        self._bus = (
            bus
            if bus is not None
            else open_bus(str(params['can.interface']), str(params['can.channel']))
        )
        # The receive path on a thread of its own, SCHED_FIFO just below rt.priority (the
        # cycle threads') where permitted: a cycle's stamp is its bus time either way, but
        # a receive thread kept off the CPU falls behind the bus (core.realtime's
        # data_path_priority); recv timeout 0.1 s: stop() joins it within that.
        self._receive_error: Exception | None = None
        self._receiver = ReceiveThread(
            self._bus,
            self._on_frame,
            self._on_receive_error,
            'state-receive',
            data_path_priority(int(params['rt.priority'])),
            poll_s=0.1,
        ).start()
        log_grant(self.get_logger(), self._receiver.grant, 'the receive thread')
        self.get_logger().info(
            f'listening on {params["can.interface"]}:{params["can.channel"]} for the yaw '
            f'(node {params["drives.yaw.node_id"]}) and crank '
            f'(node {params["drives.crank.node_id"]}) drives'
        )

    # ------------------------------------------------------------------ parameters
    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        result = check(PARAMETERS, parameters)
        if not result.successful:
            return result
        # Run-time changes: applied here, once rclpy and the specs have checked them.
        tracker = getattr(self, '_tracker', None)
        if tracker is not None:
            with self._lock:
                for parameter in parameters:
                    if parameter.name == 'limits.head_radius':
                        tracker.head_radius = float(parameter.value)
                    elif parameter.name == 'state.trail_length':
                        self._trail.resize(int(parameter.value))
        return result

    # ------------------------------------------------------------------ CAN side
    def _on_receive_error(self, exc: Exception) -> None:
        """Receive thread: keep the error for /diagnostics; the thread reads on."""
        if self._receive_error is None:
            self.get_logger().error(f'CAN receive failed: {exc}')
        self._receive_error = exc

    def _on_frame(self, message: can.Message) -> None:
        """Receive thread: feed the tracker (it never raises on traffic), queue cycles.

        A frame after a receive error means the bus is back: the error is cleared (it
        stayed in /diagnostics as ERROR for good once the interface had gone down and up).
        """
        failed = self._receive_error
        if failed is not None:
            self._receive_error = None
            self.get_logger().info(f'CAN receive back after: {failed}')
        with self._lock:
            self._tracker.feed_message(message)
            cycles = self._tracker.take_cycles()
            if self._cycles_per_publish > 1:
                first = self._cycles_taken
                self._cycles_taken += len(cycles)
                cycles = [
                    c for k, c in enumerate(cycles, first) if k % self._cycles_per_publish == 0
                ]
            if cycles:
                now = self.get_clock().now()
                for cycle in cycles:
                    if len(self._outbox) >= self._backlog:
                        self._outbox.popleft()
                        self._cycles_dropped += 1
                    self._outbox.append((self._measured_at(cycle, now), cycle))
        if cycles:
            self._wake.trigger()

    def _measured_at(self, cycle: CycleSample, now: Time) -> Time:
        """Return a cycle's stamp: when its newest TPDO1 reached the bus, on the node's clock.

        The bus's timestamp (Unix time) when the node's clock is the system's, so that a
        receive thread held up by the executor or the GIL does not shift the measurement;
        the node's time now under simulated time, or for a timestamp of another time base
        (:func:`~spheroplat_ros.core.can.frame_time.arrival_time`).
        """
        clock = self.get_clock()
        if clock.clock_type == ClockType.STEADY_TIME or getattr(
            clock, 'ros_time_is_active', False
        ):
            return now
        now_s = now.nanoseconds * 1e-9
        stamp_s = arrival_time(cycle.timestamp, wall_now=now_s, now=now_s)
        return Time(nanoseconds=round(stamp_s * 1e9), clock_type=now.clock_type)

    # ------------------------------------------------------------------ ROS side
    def _snapshot(
        self,
    ) -> tuple[tuple[tuple[float, ...], tuple[float, ...]] | None, PlatformState | None, str]:
        with self._lock:
            active = self._tracker.active_joints()
            try:
                state = self._tracker.platform_state()
                error = ''
            except LinkageError as exc:
                state, error = None, str(exc)
            return active, state, error

    @quiet_at_shutdown
    def _publish_cycles(self) -> None:
        """Publish every queued cycle, oldest first (guard condition of the receive thread)."""
        with self._lock:
            queued = list(self._outbox)
            self._outbox.clear()
        for stamp, cycle in queued:
            self._publish_cycle(stamp.to_msg(), cycle)

    def _publish_cycle(self, stamp: Any, cycle: CycleSample) -> None:
        try:
            state = self._tracker.state_of(cycle)
        except LinkageError as error:
            # The crank reads an angle the linkage cannot take: publish what the drives
            # say, and no made-up pose of the chair or the head.
            if str(error) != self._linkage_error:
                self.get_logger().error(f'no linkage pose for the measured crank: {error}')
            self._linkage_error = str(error)
            self._publish_joints(stamp, ACTIVE_JOINTS, cycle.positions, cycle.velocities)
            return
        self._linkage_error = ''
        self._publish_joints(stamp, state.joint_names, state.positions, state.velocities)

        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = self._frame_id
        p, q = pose.pose.position, pose.pose.orientation
        p.x, p.y, p.z = state.head_position
        q.x, q.y, q.z, q.w = state.chair_orientation
        self._pose_pub.publish(pose)
        self._deviation_pub.publish(Float64(data=state.head_deviation))
        self._latest = state

    def _publish_joints(
        self,
        stamp: Any,
        names: tuple[str, ...],
        positions: tuple[float, ...],
        velocities: tuple[float, ...],
    ) -> None:
        joints = JointState()
        joints.header.stamp = stamp
        joints.name = list(names)
        joints.position, joints.velocity = list(positions), list(velocities)
        self._joint_pub.publish(joints)
        self._cycles_published += 1  # a cycle counts as published once its joints went out

    @quiet_at_shutdown
    def _publish_markers(self) -> None:
        """Timer: draw the newest published state, if it is new since the last drawing."""
        state = self._latest
        if state is None or state is self._latest_marked:
            return
        self._latest_marked = state
        yaw, _ = state.joint('yaw')
        crank, _ = state.joint('crank')
        with self._lock:
            self._trail.append(state.head_position)
            trail = self._trail.points()
            head_radius = self._tracker.head_radius
        stamp = self.get_clock().now().to_msg()
        specs = platform_markers(
            self._tracker.kinematics, self._dims, yaw, crank, head_radius=head_radius, trail=trail
        )
        self._marker_pub.publish(MarkerArray(markers=[self._marker(s, stamp) for s in specs]))

    def _marker(self, spec: MarkerSpec, stamp: Any) -> Marker:
        marker = Marker()
        marker.header.stamp = stamp
        marker.header.frame_id = self._frame_id
        marker.ns, marker.id = spec.namespace, spec.marker_id
        marker.type, marker.action = _SHAPES[spec.shape], Marker.ADD
        p, q = marker.pose.position, marker.pose.orientation
        p.x, p.y, p.z = spec.position
        q.x, q.y, q.z, q.w = spec.orientation
        marker.scale.x, marker.scale.y, marker.scale.z = spec.scale
        r, g, b, a = spec.colour
        marker.color = ColorRGBA(r=r, g=g, b=b, a=a)
        marker.points = [Point(x=x, y=y, z=z) for x, y, z in spec.points]
        return marker

    @quiet_at_shutdown
    def _publish_diagnostics(self) -> None:
        active, state, error = self._snapshot()
        report = self.tracker_report()
        with self._lock:
            malformed = self._tracker.counters.malformed
            dropped = self._cycles_dropped
        receive_error = self._receive_error
        drives = DiagnosticStatus(name=f'{self.get_name()}: drives', hardware_id='can')
        if receive_error is not None:
            drives.level, drives.message = (
                DiagnosticStatus.ERROR,
                f'CAN receive failed: {receive_error}',
            )
        elif active is None:
            drives.level, drives.message = DiagnosticStatus.STALE, 'waiting for both TPDO1s'
        elif dropped > self._dropped_reported:
            drives.level = DiagnosticStatus.WARN
            drives.message = (
                f'{dropped - self._dropped_reported} cycle(s) dropped: the '
                'executor fell more than state.cycle_backlog cycles behind'
            )
            self.get_logger().warning(drives.message, throttle_duration_sec=5.0)
        elif malformed > self._malformed_reported:
            drives.level = DiagnosticStatus.WARN
            drives.message = (
                f'{malformed - self._malformed_reported} frame(s) on a drive '
                'identifier refused (wrong length)'
            )
            self.get_logger().warning(drives.message, throttle_duration_sec=5.0)
        else:
            drives.level, drives.message = DiagnosticStatus.OK, 'receiving'
        self._malformed_reported = malformed
        self._dropped_reported = dropped
        drives.values = [KeyValue(key=k, value=v) for k, v in report.items()]
        drives.values.append(
            KeyValue(key=JOINT_STATE_READERS, value=str(self._joint_pub.get_subscription_count()))
        )

        head = DiagnosticStatus(name=f'{self.get_name()}: head sphere', hardware_id='platform')
        if state is None:
            head.level = DiagnosticStatus.ERROR if error else DiagnosticStatus.STALE
            head.message = error or 'no linkage pose yet'
        else:
            inside = state.head_within_radius
            head.level = DiagnosticStatus.OK if inside else DiagnosticStatus.WARN
            head.message = (
                f'head {state.head_deviation * 1000.0:.1f} mm from neutral, '
                f'{"inside" if inside else "OUTSIDE"} r = '
                f'{state.head_radius * 1000.0:.1f} mm'
            )
            head.values = [
                KeyValue(key='head deviation (m)', value=f'{state.head_deviation:.6f}'),
                KeyValue(key='tilt (rad)', value=f'{state.tilt:.6f}'),
            ]
        array = DiagnosticArray(status=[drives, head])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)

    def tracker_report(self) -> dict[str, str]:
        """Return the counts and states that ``/diagnostics`` reports, taken under the lock.

        The tracker's report (frames, drive states, cycles closed), and the cycles
        published and dropped.
        """
        with self._lock:
            report = self._tracker.report()
            report['cycles dropped (backlog full)'] = str(self._cycles_dropped)
        report['cycles published'] = str(self._cycles_published)
        return report

    def destroy_node(self) -> None:
        """Stop the receive thread, release a bus the node opened, then the node."""
        receiver = getattr(self, '_receiver', None)
        if receiver is not None:
            receiver.stop()
        if getattr(self, '_owns_bus', False):
            self._bus.shutdown()
        logging_bridge.remove(self)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run spheroplat_ros state``."""
    publish_asynchronously()  # before rclpy.init: realtime_log.PUBLICATION_MODE
    init_node_process(args)  # nodes/shutdown: rclpy's signal handlers off
    node = StateNode()
    wake_for_signals(node)
    try:
        claim_process_priority(node, MONITOR_EXECUTOR_PRIORITY)  # before the executor's threads
        spin_until_shutdown(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # before the spin: during the scheduling claim
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

"""``ros2 run spheroplat_ros cueing``: vehicle or telexistence motion to platform setpoints.

Inputs (each optional and remappable; the first fresh one in this order is used):

* ``vehicle/imu`` (sensor_msgs/Imu): ``linear_acceleration`` is the specific force with
  gravity (REP 145), ``angular_velocity`` the body rates, in the frame and signs that
  ``cueing.input_convention`` names (default REP 103);
* ``vehicle/accel`` (geometry_msgs/AccelStamped): ``accel.linear`` as kinematic
  acceleration (``cueing.accel_includes_gravity`` false, the default) or specific
  force; it carries no angular velocity, so the rotational channels rest;
* ``vehicle/odom`` (nav_msgs/Odometry): the body twist (REP 103); the specific force is
  derived from it without a noisy derivative (:class:`OdometryToSpecificForce`).

Output: ``platform/setpoint`` (sensor_msgs/JointState), names ``["yaw", "crank"]``,
position (rad) and velocity (rad/s), at ``cueing.output_rate`` (default 250 Hz; 1 kHz
works) whatever the input rate: one message per period, stamped with its period's time
on the node's clock (a late wake-up publishes the periods it missed). The output runs on
a thread of its own (``cueing-output``, :class:`~spheroplat_ros.core.realtime.PeriodicLoop`)
at SCHED_FIFO one level below ``rt.priority`` (under the cycle threads:
:func:`~spheroplat_ros.core.realtime.data_path_priority`) where the OS permits, never on
the executor: beside a busy
process the executor's timer was held off for more than ``driver.setpoint_timeout``
(0.1 s) twice in a 60 s demo, and the driver ramped the chair to neutral mid-drive. The
executor's callbacks (inputs, parameters, diagnostics) share the cueing core with it
under one lock.
``/diagnostics`` (every second): setpoints published, of them published late, the
readers platform/setpoint has matched, and the input in use.

The algorithm is ``cueing.algorithm``'s: the classical washout
(:class:`spheroplat_ros.core.cueing.washout.ClassicalWashout`) or the MPC
(:class:`spheroplat_ros.core.cueing.mpc.ModelPredictiveCueing`, whose solves, fallbacks
to the washout and last solve time /diagnostics reports); this node only
turns messages into samples and setpoints into messages. Refused samples (NaN, inf,
absurd) are logged at most once a second with the reason. Parameters are declared with
descriptors from their specs (:data:`PARAMETERS`; the values come from
``--params-file config/platform.yaml``) and validated when set; geometry and limits are
read-only here (shared with the driver).
"""

from __future__ import annotations

import copy
import math
import threading
from collections.abc import Mapping
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import Imu, JointState

from spheroplat_ros.core.cueing.algorithm import Cueing, cueing_from_parameters
from spheroplat_ros.core.cueing.input_conventions import (
    InputConvention,
    OdometryToSpecificForce,
    convention,
)
from spheroplat_ros.core.cueing.mpc import ModelPredictiveCueing
from spheroplat_ros.core.cueing.parameters import CUEING_PARAMETERS
from spheroplat_ros.core.cueing.washout import (
    CueingConfig,
    CueingError,
    VehicleSample,
)
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS, GEOMETRY_PARAMETERS
from spheroplat_ros.core.motion.limits import JOINT_LIMIT_PARAMETERS
from spheroplat_ros.core.parameters import by_name
from spheroplat_ros.core.realtime import RT_PARAMETERS, PeriodicLoop, data_path_priority
from spheroplat_ros.nodes import logging_bridge
from spheroplat_ros.nodes.parameters import check, declare, guard_parameter_services
from spheroplat_ros.nodes.realtime_log import enable_stack_dump, freeze_start_up, log_grant
from spheroplat_ros.nodes.shutdown import init_node_process, quiet_at_shutdown

#: Input topics in priority order.
SOURCES = ('imu', 'accel', 'odom')
#: Longest lag (s) one timer callback catches up with; past it the grid restarts at now.
MAX_CATCH_UP = 1.0
#: Parameters the cueing reads, by name: the platform's geometry and joint limits
#: (read-only, shared with the driver), the output thread's scheduling, and its own.
PARAMETERS = by_name(
    (*GEOMETRY_PARAMETERS, *JOINT_LIMIT_PARAMETERS, *RT_PARAMETERS, *CUEING_PARAMETERS)
)
#: The name of the thread that publishes the setpoints (its line in the node's log).
OUTPUT_THREAD = 'cueing-output'
#: s between this node's /diagnostics messages.
DIAGNOSTICS_PERIOD = 1.0
#: The /diagnostics key of how many readers platform/setpoint has matched.
SETPOINT_READERS = 'platform/setpoint readers'
#: The /diagnostics keys of the MPC's solves and of those that fell back to the washout.
MPC_SOLVES = 'MPC solves'
MPC_FALLBACKS = 'MPC fallbacks to the washout'


def _seconds(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


class CueingNode(Node):
    """Subscribes to the vehicle's motion, publishes ``platform/setpoint`` at a fixed rate."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('cueing', **kwargs)
        guard_parameter_services(self)  # a request of no known type: refused, not a crash
        logging_bridge.install(self, 'spheroplat_ros.core.cueing')
        params = declare(self, PARAMETERS.values())
        self._washout: Cueing = cueing_from_parameters(params)  # raises with the reason
        config = self._washout.config
        if config.preview:
            self.get_logger().warning('cueing.preview: live input has no future; ignored')
        self._convention: InputConvention = convention(config.input_convention)
        self._odometry = OdometryToSpecificForce()
        self._odometry_time: float | None = None
        self._last_seen: dict[str, float] = {}
        self._pending: CueingConfig | None = None
        # The cueing core, shared by the output thread (step) and the executor (submit,
        # reconfigure, diagnostics): one at a time.
        self._core_lock = threading.Lock()
        self._output_lock = threading.Lock()  # the setpoint grid (_publish_due)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._publisher = self.create_publisher(JointState, 'platform/setpoint', 10)
        self.create_subscription(Imu, 'vehicle/imu', self._on_imu, qos_profile_sensor_data)
        self.create_subscription(
            AccelStamped, 'vehicle/accel', self._on_accel, qos_profile_sensor_data
        )
        self.create_subscription(Odometry, 'vehicle/odom', self._on_odom, qos_profile_sensor_data)
        self._next_time: int | None = None  # ns on the node's clock
        self.published = 0  #: setpoints published
        self.caught_up = 0  #: of them, published late by a wake-up that caught up
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)
        self._output = PeriodicLoop(
            self._publish_due,
            config.dt,
            OUTPUT_THREAD,
            data_path_priority(int(params['rt.priority'])),
        ).start()
        log_grant(self.get_logger(), self._output.grant, OUTPUT_THREAD)
        self.get_logger().info(
            f'cueing ({config.algorithm}) in {config.mode} mode, {config.input_convention} '
            'input, setpoints at '
            f'{config.output_rate:g} Hz'
        )

    # ------------------------------------------------------------------ parameters
    def _values(self, changes: Mapping[str, Any] | None = None) -> dict[str, Any]:
        values = {name: self.get_parameter(name).value for name in PARAMETERS}
        values.update(changes or {})
        return values

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse a change that the cueing cannot take, saying why; nothing changes then."""
        washout = getattr(self, '_washout', None)
        if washout is None:  # declaration time: checked by from_parameters in __init__
            return SetParametersResult(successful=True)
        result = check(PARAMETERS, parameters)
        if not result.successful:
            return result
        try:
            config = CueingConfig.from_parameters(
                self._values({p.name: p.value for p in parameters})
            )
            washout.check_reconfigure(config)
        except CueingError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = config
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        if self._pending is not None:
            with self._core_lock:
                self._washout.reconfigure(self._pending)
            self._pending = None
            self.get_logger().info(
                'cueing reconfigured: ' + ', '.join(f'{p.name}={p.value}' for p in parameters)
            )

    # ------------------------------------------------------------------ inputs
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _preferred(self, source: str, now: float) -> bool:
        """Whether ``source`` drives the cueing: no higher-priority source is fresh."""
        self._last_seen[source] = now
        timeout = self._washout.config.stale_timeout
        for better in SOURCES[: SOURCES.index(source)]:
            seen = self._last_seen.get(better)
            if seen is not None and now - seen <= timeout:
                return False
        return True

    def _submit(self, sample: VehicleSample, source: str) -> None:
        with self._core_lock:
            reason = self._washout.submit(sample)
        if reason is not None:
            self.get_logger().warning(
                f'vehicle/{source} refused: {reason}', throttle_duration_sec=1.0
            )

    def _on_imu(self, message: Imu) -> None:
        now = self._now()
        if not self._preferred('imu', now):
            return
        a, w = message.linear_acceleration, message.angular_velocity
        f, rates = self._convention.to_flu((a.x, a.y, a.z), (w.x, w.y, w.z))
        self._submit(VehicleSample(now, f, rates), 'imu')

    def _on_accel(self, message: AccelStamped) -> None:
        now = self._now()
        if not self._preferred('accel', now):
            return
        a = message.accel.linear
        f, _ = self._convention.to_flu(
            (a.x, a.y, a.z), None, gravity_included=self._washout.config.accel_includes_gravity
        )
        self._submit(VehicleSample(now, f, None), 'accel')

    def _on_odom(self, message: Odometry) -> None:
        now = self._now()
        if not self._preferred('odom', now):
            self._odometry.reset()
            return
        v, w = message.twist.twist.linear, message.twist.twist.angular
        stamp = _seconds(message.header.stamp)
        if (
            self._odometry_time is not None
            and now - self._odometry_time > self._washout.config.stale_timeout
        ):
            self._odometry.reset()
        self._odometry_time = now
        rates = (w.x, w.y, w.z)
        f = self._odometry.update(stamp if stamp > 0.0 else now, (v.x, v.y, v.z), rates)
        if f is not None:
            self._submit(VehicleSample(now, f, rates), 'odom')

    # ------------------------------------------------------------------ output
    @quiet_at_shutdown
    def _publish_due(self) -> None:
        """Step the cueing for every period due by now and publish each setpoint.

        Called by the output thread every period. The setpoints sample one trajectory
        on a fixed grid (the period of ``cueing.output_rate``), each stamped with its
        grid time: a late wake-up publishes the periods it missed (up to
        :data:`MAX_CATCH_UP` s), so the cueing's time keeps up with the clock and every
        message is exactly one period after the previous one.
        """
        with self._output_lock:  # one caller at a time (the thread; a test's call)
            period = round(1e9 * self._washout.config.dt)  # ns: integer time, no float drift
            now = self.get_clock().now().nanoseconds
            if self._next_time is None or now - self._next_time > MAX_CATCH_UP * 1e9:
                if self._next_time is not None:
                    self.get_logger().warning(
                        f'cueing fell {(now - self._next_time) * 1e-9:.3f} s behind the clock: '
                        'skipping',
                        throttle_duration_sec=1.0,
                    )
                self._next_time = now
            steps = 0
            while self._next_time <= now + period // 2:
                t = self._next_time
                with self._core_lock:
                    out = self._washout.step(t * 1e-9)
                message = JointState()
                message.header.stamp = Time(nanoseconds=t).to_msg()
                message.name = list(ACTIVE_JOINTS)
                message.position = [out.yaw.position, out.crank.position]
                message.velocity = [out.yaw.velocity, out.crank.velocity]
                self._publisher.publish(message)
                self.published += 1
                self._next_time = t + period
                steps += 1
            self.caught_up += max(steps - 1, 0)

    @quiet_at_shutdown
    def _publish_diagnostics(self) -> None:
        """Report the setpoint stream: published, caught up, matched readers, the input."""
        now = self._now()
        timeout = self._washout.config.stale_timeout
        fresh = [s for s in SOURCES if now - self._last_seen.get(s, -math.inf) <= timeout]
        status = DiagnosticStatus(
            name=f'{self.get_name()}: setpoints',
            hardware_id=self.get_name(),
            level=DiagnosticStatus.OK,
        )
        status.message = (
            f'following vehicle/{fresh[0]}' if fresh else 'no fresh input: returning to neutral'
        )
        if self._output.error is not None:
            status.level = DiagnosticStatus.ERROR
            status.message = f'no setpoints: the output stopped: {self._output.error!r}'
        status.values = [
            KeyValue(key='setpoints published', value=str(self.published)),
            KeyValue(key='published late (caught up)', value=str(self.caught_up)),
            KeyValue(key=SETPOINT_READERS, value=str(self._publisher.get_subscription_count())),
            KeyValue(key='cueing algorithm', value=self._washout.config.algorithm),
        ]
        if isinstance(self._washout, ModelPredictiveCueing):
            with self._core_lock:
                stats = copy.copy(self._washout.stats)
            status.values += [
                KeyValue(key=MPC_SOLVES, value=str(stats.solves)),
                KeyValue(key=MPC_FALLBACKS, value=str(stats.fallbacks)),
                KeyValue(key='MPC last solve ms', value=f'{1e3 * stats.last_solve_s:.3f}'),
                KeyValue(key='MPC last status', value=stats.last_status),
            ]
            if stats.fallbacks:
                status.level = max(status.level, DiagnosticStatus.WARN)
                status.message += f'; {stats.fallbacks} MPC solves fell back to the washout'
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    @property
    def washout(self) -> Cueing:
        """The cueing core (tests read its state)."""
        return self._washout

    def destroy_node(self) -> None:
        """Stop the output thread and the core's log forwarding, then destroy the node."""
        self._output.stop()
        logging_bridge.remove(self)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run spheroplat_ros cueing``.

    The setpoints go out from the node's own output thread; the inputs, parameters and
    diagnostics are spun by ``rclpy.experimental.EventsExecutor``, which costs half the
    CPU of the default SingleThreadedExecutor for the same callbacks
    (``bench/bench_cueing.py``; docs/cueing.md has the numbers).
    """
    init_node_process(args)  # nodes/shutdown: rclpy's signal handlers off
    node = CueingNode()
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        # In the try: Ctrl-C during the start-up's full collection ends the node as
        # quietly as during the spin (seen: a KeyboardInterrupt out of gc.collect()).
        enable_stack_dump()
        freeze_start_up(node)  # a full collection would hold the 250 Hz output back by 25 ms+
        # Not executor.spin(): in rclpy 7.1 the EventsExecutor's spin() does not return
        # after SIGINT/SIGTERM (it keeps a core busy); spin_once() raises as it should.
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

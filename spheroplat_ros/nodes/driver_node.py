"""``ros2 run spheroplat_ros driver``: the CANopen master of the yaw and crank drives.

    ros2 run spheroplat_ros driver --ros-args --params-file config/platform.yaml
    ros2 lifecycle set /driver configure && ros2 lifecycle set /driver activate

A lifecycle node (rclpy.lifecycle) around
:class:`~spheroplat_ros.core.driver.drive_master.DriveMaster`:

* **configure** opens the bus (``can.interface`` / ``can.channel``, vcan0 by default) and
  runs the start-up: NMT reset communication, boot-up, SDO configuration, NMT start;
  the cycle thread starts (the master's heartbeat, supervision).
* **the cycle** runs on threads of its own, never on the executor: the receive thread
  (every frame, and in BCM mode the RPDOs of each SYNC) and the cycle thread (SYNC
  unless the kernel sends it, RPDOs, supervision, heartbeat). Each asks for
  SCHED_FIFO ``rt.priority`` (0: off) and logs in one line what it got
  (:mod:`spheroplat_ros.core.realtime`, docs/realtime.md).
* **activate** starts the SYNC/RPDO cycle and enables both drives (0x06, 0x07, 0x0F).
* **deactivate** brakes the joints to rest within their limits and disables the drives.
* **cleanup** / **shutdown** release the bus and everything on it (shutdown from active
  brakes and disables first).

What each transition and service does to the drives, in which order and within which
times, is a sequence of the core (:mod:`spheroplat_ros.core.driver.lifecycle`); the node
calls it and logs or answers the outcome.

Without a lifecycle manager, ``driver.autostart:=true`` configures and activates at start.
A ``change_state`` request the current state does not offer is answered ``success:
false`` (:mod:`~spheroplat_ros.nodes.lifecycle_guard`; rclpy 7.1.6 would end the spin).

Topics and services:

* ``platform/setpoint`` (sensor_msgs/JointState, in): joints by name (``yaw``, ``crank``),
  position (rad) and optional velocity (rad/s). Malformed messages (missing joints,
  lengths, NaN/inf) are refused with a throttled warning. Every target goes through the
  motion limiter; no setpoint for ``driver.setpoint_timeout`` s ramps to neutral.
* ``driver/init``, ``driver/halt`` (quick stop, latched), ``driver/recover`` (fault reset,
  re-enable): std_srvs/Trigger, named as ros2_canopen names them. While a lifecycle
  transition runs, init and recover answer ``success: false`` (both restart or re-enable
  the drives that the transition is moving); halt always acts at once.
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, out): each drive's NMT state, CiA 402
  state, statusword, position, following error and faults, and the bus state.

The drives' measured joint states are published by the state node (it decodes the
TPDO1s itself), so the driver publishes none.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import can
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, qos_profile_services_default
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from spheroplat_ros.core.can.can_bus import CAN_BUS_PARAMETERS, CAN_CYCLE_PARAMETERS, open_bus
from spheroplat_ros.core.can.canopen_ids import DRIVE_NODE_ID_PARAMETERS, NmtState
from spheroplat_ros.core.can.cia402 import Cia402State
from spheroplat_ros.core.can.device_description import DEVICE_PARAMETERS
from spheroplat_ros.core.driver.config import DRIVER_PARAMETERS, MasterConfig
from spheroplat_ros.core.driver.drive_master import CycleRunner, DriveMaster
from spheroplat_ros.core.driver.lifecycle import activate, deactivate, restart_drives, shut_down
from spheroplat_ros.core.driver.setpoints import SetpointError, parse_setpoint
from spheroplat_ros.core.driver.status import MasterError, MasterPhase, MasterStatus
from spheroplat_ros.core.driver.supervision import FOLLOWING_ERROR_PARAMETERS
from spheroplat_ros.core.motion.joint_scaling import SCALING_PARAMETERS
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS, GEOMETRY_PARAMETERS
from spheroplat_ros.core.motion.limits import JOINT_LIMIT_PARAMETERS
from spheroplat_ros.core.parameters import by_name, expand
from spheroplat_ros.core.realtime import (
    CONTROL_EXECUTOR_PRIORITY,
    CYCLE_CPU_PARAMETERS,
    RT_PARAMETERS,
)
from spheroplat_ros.nodes import logging_bridge
from spheroplat_ros.nodes.executor import QueueOnceMultiThreadedExecutor
from spheroplat_ros.nodes.lifecycle_guard import GuardedLifecycleNode
from spheroplat_ros.nodes.parameters import check, declare, guard_parameter_services
from spheroplat_ros.nodes.realtime_log import (
    claim_process_priority,
    freeze_start_up,
    log_grant,
    publish_asynchronously,
)
from spheroplat_ros.nodes.shutdown import (
    init_node_process,
    quiet_at_shutdown,
    spin_until_shutdown,
    wake_for_signals,
)

#: Warnings about refused setpoints at most this often (s).
SETPOINT_WARNING_PERIOD = 1.0

#: QoS of driver/init, driver/halt, driver/recover: rmw's for services, but keeping every
#: request. With its depth of 10, calls beyond the tenth at once were dropped unanswered
#: (30 at once: 10 answers); a reliable reader that keeps all holds the client back instead.
SERVICE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=qos_profile_services_default.reliability,
    durability=qos_profile_services_default.durability,
)

#: Every parameter the driver reads, by name (values: config/platform.yaml). Geometry,
#: limits, bus and drives are read-only: changing them under a moving platform makes no
#: sense (cleanup, edit, configure).
PARAMETERS = by_name(
    (
        *GEOMETRY_PARAMETERS,
        *JOINT_LIMIT_PARAMETERS,
        *CAN_BUS_PARAMETERS,
        *CAN_CYCLE_PARAMETERS,
        *expand(
            (
                *DRIVE_NODE_ID_PARAMETERS,
                *SCALING_PARAMETERS,
                *FOLLOWING_ERROR_PARAMETERS,
                *DEVICE_PARAMETERS,
            ),
            ACTIVE_JOINTS,
        ),
        *DRIVER_PARAMETERS,
        *RT_PARAMETERS,
        *CYCLE_CPU_PARAMETERS,
    )
)


_Transition = Callable[['DriverNode', LifecycleState], TransitionCallbackReturn]


def _one_at_a_time(transition: _Transition) -> _Transition:
    """Run a lifecycle transition holding the drives: init and recover refuse meanwhile."""

    @functools.wraps(transition)
    def run(node: DriverNode, state: LifecycleState) -> TransitionCallbackReturn:
        with node._drives_busy:
            return transition(node, state)

    return run


class DriverNode(GuardedLifecycleNode):
    """The driver's lifecycle node; ``bus`` may be injected (tests), else built in configure."""

    def __init__(self, bus: can.BusABC | None = None, **kwargs: Any) -> None:
        super().__init__('driver', **kwargs)
        guard_parameter_services(self)  # a request of no known type: refused, not a crash
        logging_bridge.install(self, 'spheroplat_ros.core.driver')
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        declare(self, PARAMETERS.values())
        self._injected_bus = bus
        self._bus: can.BusABC | None = None
        self.master: DriveMaster | None = None
        self._cycle: CycleRunner | None = None
        # Held by a lifecycle transition, or by driver/init or driver/recover: both sides
        # restart or enable the drives, and two at once fought over them (an init during
        # configure failed its SDO start-up; a recover during deactivate re-enabled the
        # drives it was disabling). A transition waits for a service; a service refuses.
        self._drives_busy = threading.Lock()

        # The cycle is not an executor callback: it runs on the CycleRunner's thread (and
        # the master's receive thread), real-time where permitted, so that neither the
        # executor nor DDS nor a blocking service can hold it up; enabling *needs* the
        # cycle to run while a lifecycle transition blocks.
        # Callback groups, each mutually exclusive (as in ros2/examples callback_group.py),
        # on a multi-threaded executor (nodes/executor.py: rclpy's, without its repeated
        # hand-out of queued callbacks, which stalled this node for up to 2 s at a time):
        # * setpoint: the platform/setpoint subscription. Exclusive so setpoints are taken
        #   in order; apart from the control group so a burst of them never delays a cycle.
        # * services: driver/init, driver/halt, driver/recover and the diagnostics timer.
        #   Exclusive so the requests never interleave (recover and init both restart the
        #   drives); they block for seconds, so they get their own thread.
        # The lifecycle transitions run in the node's default group (rclpy's choice).
        self._setpoint_group = MutuallyExclusiveCallbackGroup()
        self._service_group = MutuallyExclusiveCallbackGroup()

        self.create_subscription(
            JointState,
            'platform/setpoint',
            self._on_setpoint,
            10,
            callback_group=self._setpoint_group,
        )
        # Private names (~/init: /driver/init for the node 'driver'): they follow the
        # node's name and namespace, as its lifecycle services (~/change_state) do.
        for name, handler in (
            ('~/init', self._on_init),
            ('~/halt', self._on_halt),
            ('~/recover', self._on_recover),
        ):
            self.create_service(
                Trigger, name, handler, qos_profile=SERVICE_QOS, callback_group=self._service_group
            )
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(
            float(self._param('driver.diagnostics_period')),
            self._publish_diagnostics,
            callback_group=self._service_group,
        )
        self._autostart: Timer | None = None
        if self._param('driver.autostart'):
            self._autostart = self.create_timer(
                0.0, self._run_autostart, callback_group=self._service_group
            )
            self.get_logger().info('unconfigured; driver.autostart: configuring and activating')
        else:
            self.get_logger().info(
                'unconfigured; `ros2 lifecycle set /driver configure`, then '
                '`activate` enables the drives'
            )

    # ------------------------------------------------------------------ parameters
    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        result = check(PARAMETERS, parameters)
        if not result.successful:
            return result
        for parameter in parameters:
            if (
                parameter.name == 'driver.setpoint_timeout'
                and self.has_parameter('can.cycle_period')
                and parameter.value < self._param('can.cycle_period')
            ):
                return SetParametersResult(
                    successful=False, reason='driver.setpoint_timeout must be >= can.cycle_period'
                )
        return result

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        master = getattr(self, 'master', None)
        for parameter in parameters:
            if parameter.name == 'driver.setpoint_timeout' and master is not None:
                master.config = replace(master.config, setpoint_timeout=float(parameter.value))

    def _parameter_values(self) -> dict[str, Any]:
        return {name: self._param(name) for name in PARAMETERS}

    # ------------------------------------------------------------------ lifecycle
    @_one_at_a_time
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the bus, start the receive and cycle threads, start the drives up."""
        params = self._parameter_values()
        try:
            config = MasterConfig.from_parameters(params)
        except (ValueError, KeyError) as exc:
            self.get_logger().error(f'configure: invalid parameters: {exc}')
            return TransitionCallbackReturn.FAILURE
        interface = str(params['can.interface'])
        try:
            # The kernel's BCM frames reach our raw socket by themselves; python-can's
            # thread-based periodic sender (other interfaces) only with our own messages.
            self._bus = self._injected_bus or open_bus(
                interface,
                str(params['can.channel']),
                receive_own_messages=config.use_bcm_sync and interface != 'socketcan',
            )
        except (can.CanError, OSError, ValueError) as exc:
            self.get_logger().error(
                f'configure: cannot open {interface}:{params["can.channel"]}: {exc}'
            )
            return TransitionCallbackReturn.FAILURE
        # The master says each fault once (FAULT ...), through the logging bridge.
        self.master = DriveMaster(self._bus, config)
        log_grant(self.get_logger(), self.master.open(), 'the receive thread')
        self._cycle = CycleRunner(self.master).start()
        log_grant(self.get_logger(), self._cycle.grant, 'the cycle thread')
        try:
            self.master.start_up()
        except MasterError as exc:
            self.get_logger().error(f'configure: start-up failed: {exc}')
            self._release()
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(
            f'configured {", ".join(f"{d.name} (node {d.node_id})" for d in config.drives)} on '
            f'{interface}:{params["can.channel"]}, cycle {config.cycle_period * 1e3:g} ms, '
            f'SYNC from {"the kernel (BCM)" if config.use_bcm_sync else "the cycle thread"}'
        )
        freeze_start_up(self)  # the master, its object dictionaries: kept until cleanup
        return TransitionCallbackReturn.SUCCESS

    @_one_at_a_time
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the cycle and enable both drives (operation enabled)."""
        master = self.master
        assert master is not None
        try:
            activate(master)
        except MasterError as exc:
            self.get_logger().error(f'activate: {exc}; quick stop, cycle stopped')
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(
            'active: both drives in operation enabled, following platform/setpoint'
        )
        return super().on_activate(state)

    @_one_at_a_time
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Brake to rest within the limits, then disable both drives and stop the cycle."""
        master = self.master
        assert master is not None
        try:
            deactivate(master)
        except MasterError as exc:
            self.get_logger().error(f'deactivate: {exc}; quick stop')
        return super().on_deactivate(state)

    @_one_at_a_time
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the master, the timer and the bus."""
        self._release()
        return TransitionCallbackReturn.SUCCESS

    @_one_at_a_time
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Bring the drives to rest (if enabled) and release everything."""
        self._release(graceful=True)
        return TransitionCallbackReturn.SUCCESS

    @_one_at_a_time
    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Quick-stop, release everything and go back to unconfigured."""
        if self.master is not None:
            self.master.halt()  # at once, whatever the release then manages
        self._release(quick_stop_first=True)
        return TransitionCallbackReturn.SUCCESS

    def _release(self, graceful: bool = False, quick_stop_first: bool = False) -> None:
        """Stop the master and its threads.

        ``graceful``: the drives brought to rest and disabled first; ``quick_stop_first``:
        a few cycles of quick stop first (:func:`~.lifecycle.shut_down`).
        """
        master, self.master = self.master, None
        cycle, self._cycle = self._cycle, None
        if master is not None:
            try:
                shut_down(master, cycle, graceful=graceful, quick_stop_first=quick_stop_first)
            except MasterError as exc:
                self.get_logger().error(f'shutdown: {exc}; quick stop')
        bus, self._bus = self._bus, None
        if bus is not None and bus is not self._injected_bus:
            bus.shutdown()

    def _run_autostart(self) -> None:
        if self._autostart is not None:
            self._autostart.cancel()  # one shot (destroying it inside its callback breaks)
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            self.get_logger().error('autostart: configure failed; staying unconfigured')
            return
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            self.get_logger().error('autostart: activate failed; staying inactive')

    # ------------------------------------------------------------------ callbacks
    def _on_setpoint(self, msg: JointState) -> None:
        master = self.master
        if master is None:
            return
        try:
            setpoint = parse_setpoint(msg.name, msg.position, msg.velocity, master.clock())
        except SetpointError as exc:
            self.get_logger().warning(
                f'platform/setpoint refused: {exc}', throttle_duration_sec=SETPOINT_WARNING_PERIOD
            )
            return
        master.set_setpoint(setpoint)

    def _on_init(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._without_a_transition(self._init, request, response)

    def _on_recover(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        return self._without_a_transition(self._recover, request, response)

    def _without_a_transition(
        self,
        handler: Callable[[Trigger.Request, Trigger.Response], Trigger.Response],
        request: Trigger.Request,
        response: Trigger.Response,
    ) -> Trigger.Response:
        if not self._drives_busy.acquire(blocking=False):
            response.success = False
            response.message = 'a lifecycle transition is under way: call again after it'
            return response
        try:
            return handler(request, response)
        finally:
            self._drives_busy.release()

    def _init(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        master = self.master
        response.success, response.message = False, ''
        if master is None:
            response.message = 'not configured: configure (or driver.autostart) first'
        elif master.faults:
            response.message = f'faults latched ({master.faults[0]}): call driver/recover'
        elif master.phase is MasterPhase.ENABLED:
            response.success, response.message = True, 'already initialised: operation enabled'
        else:
            try:
                enabled = restart_drives(master)
                response.success = True
                response.message = 'drives started up' + (' and enabled' if enabled else '')
            except MasterError as exc:
                response.message = str(exc)
        return response

    def _on_halt(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        master = self.master
        if master is None:
            response.success, response.message = False, 'not configured'
            return response
        master.halt()
        response.success = True
        response.message = 'quick stop of both drives; driver/recover to resume'
        return response

    def _recover(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        master = self.master
        if master is None:
            response.success, response.message = False, 'not configured'
            return response
        cleared = [str(f) for f in master.faults]
        try:
            master.recover()
        except MasterError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.message = (
            f'recovered from {"; ".join(cleared) or "no fault"}: {master.phase.value}'
        )
        return response

    # ------------------------------------------------------------------ diagnostics
    @quiet_at_shutdown
    def _publish_diagnostics(self) -> None:
        master = self.master
        array = DiagnosticArray(
            status=diagnostic_statuses(
                None if master is None else master.status(),
                str(self._param('can.interface')),
                str(self._param('can.channel')),
                self.get_name(),
            )
        )
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def destroy_node(self) -> None:
        """Bring the drives to rest and release the bus, then destroy the node."""
        self._release(graceful=True)
        logging_bridge.remove(self)
        super().destroy_node()


def _text(value: NmtState | Cia402State | None) -> str:
    if value is None:
        return '-'
    if isinstance(value, NmtState):
        return value.name.lower().replace('_', '-')
    return value.value


def diagnostic_statuses(
    status: MasterStatus | None, interface: str, channel: str, node_name: str = 'driver'
) -> list[DiagnosticStatus]:
    """One DiagnosticStatus for the bus and one per drive, named ``<node_name>: <what>``."""
    bus = DiagnosticStatus(name=f'{node_name}: bus', hardware_id=f'{interface}:{channel}')
    if status is None:
        bus.level, bus.message = DiagnosticStatus.STALE, 'unconfigured'
        return [bus]
    bus.level = (
        DiagnosticStatus.ERROR
        if status.faults or status.bus_state != 'active'
        else DiagnosticStatus.OK
    )
    bus.message = f'{status.bus_state}, {status.phase.value}'
    bus.values = [
        KeyValue(key='bus state', value=status.bus_state),
        KeyValue(key='phase', value=status.phase.value),
        KeyValue(key='cycling', value=str(status.cycling)),
        KeyValue(
            key='setpoint', value='fresh' if status.setpoint_fresh else 'stale: holding neutral'
        ),
        KeyValue(key='cycles', value=str(status.cycles)),
        KeyValue(key='SYNCs', value=str(status.syncs)),
        KeyValue(key='late SYNCs', value=str(status.late_syncs)),
        KeyValue(key='faults', value='; '.join(str(f) for f in status.faults) or '-'),
    ]
    out = [bus]
    for drive in status.drives:
        entry = DiagnosticStatus(
            name=f'{node_name}: {drive.name}', hardware_id=f'node {drive.node_id}'
        )
        if drive.faults:
            entry.level = DiagnosticStatus.ERROR
        elif (
            status.phase is MasterPhase.ENABLED
            and drive.cia402_state is not Cia402State.OPERATION_ENABLED
        ):
            entry.level = DiagnosticStatus.WARN
        else:
            entry.level = DiagnosticStatus.OK
        entry.message = _text(drive.cia402_state)
        entry.values = [
            KeyValue(key='NMT state', value=_text(drive.nmt_state)),
            KeyValue(key='CiA 402 state', value=_text(drive.cia402_state)),
            KeyValue(
                key='statusword',
                value='-' if drive.statusword is None else f'0x{drive.statusword:04X}',
            ),
            KeyValue(
                key='position (rad)',
                value='-' if drive.position is None else f'{drive.position:.6f}',
            ),
            KeyValue(key='target (rad)', value=f'{drive.target:.6f}'),
            KeyValue(key='following error (counts)', value=str(drive.following_error_counts)),
            KeyValue(key='following error (rad)', value=f'{drive.following_error:.6f}'),
            KeyValue(key='fault', value='; '.join(str(f) for f in drive.faults) or '-'),
            KeyValue(key='last EMCY', value=drive.last_emcy or '-'),
            KeyValue(key='TPDO1 received', value=str(drive.tpdo_count)),
            KeyValue(key='frames refused', value=str(drive.malformed)),
        ]
        out.append(entry)
    return out


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run spheroplat_ros driver``."""
    publish_asynchronously()  # before rclpy.init: realtime_log.PUBLICATION_MODE
    init_node_process(args)  # nodes/shutdown: rclpy's signal handlers off
    node = DriverNode()
    wake_for_signals(node)
    executor = QueueOnceMultiThreadedExecutor(num_threads=4)
    executor.add_node(node)
    try:
        # before the executor's threads start; real-time, on rt.cpu beside the simulated drives
        claim_process_priority(node, CONTROL_EXECUTOR_PRIORITY, cycle_cpu=True)
        spin_until_shutdown(node, executor.spin)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # before the spin: during the scheduling claim
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

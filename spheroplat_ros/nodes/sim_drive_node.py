"""``ros2 run spheroplat_ros sim_drive``: the platform's two CiA 402 drives, simulated.

    ros2 run spheroplat_ros sim_drive --ros-args --params-file config/platform.yaml

overridable as usual, e.g. ``... --params-file config/platform.yaml -p can.channel:=vcan1
-p drives.yaw.node_id:=5``.

Puts one simulated drive per joint of ``sim.joints`` (default yaw and crank) on the bus
``can.interface`` / ``can.channel`` names (vcan0 by default; ``virtual`` works for
in-process demos and tests), with the node ids, scaling and motor limits of the
``drives.*`` parameters and the model constants of ``sim.*``. Each drive boots from its
device description, as the driver reads it: the objects, default PDO mapping and
identity of ``drives.<joint>.eds`` (``$NODEID`` applied), or of the built-in dictionary
for ``''`` (docs/driver.md, "A new drive from its EDS"). The drives themselves
(:mod:`spheroplat_ros.core.sim.drives`) run in their own thread on the real clock; this
node only builds them from the parameters and offers fault injection:

* services (std_srvs/Trigger) ``~/<joint>/inject_<kind>`` for every kind of
  :class:`~spheroplat_ros.core.sim.drive.FaultKind` (``emcy``, ``following_error``,
  ``jam``, ``heartbeat_silence``, ``tpdo_silence``) and ``~/<joint>/clear_faults``,
  e.g. ``ros2 service call /sim_drive/yaw/inject_emcy std_srvs/srv/Trigger``;
* or the parameter ``sim.<joint>.inject_fault``: set it to a kind (or ``clear``), e.g.
  ``ros2 param set /sim_drive sim.crank.inject_fault heartbeat_silence``.

It publishes each drive's NMT and CiA 402 state, position and following error on
``/diagnostics`` every ``sim.diagnostic_period`` s.
"""

from __future__ import annotations

from typing import Any

import can
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from spheroplat_ros.core.can.can_bus import CAN_BUS_PARAMETERS, open_bus
from spheroplat_ros.core.can.canopen_ids import DRIVE_NODE_ID_PARAMETERS
from spheroplat_ros.core.can.cia402 import Cia402State
from spheroplat_ros.core.can.device_description import DEVICE_PARAMETERS
from spheroplat_ros.core.motion.joint_scaling import SCALING_PARAMETERS
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS
from spheroplat_ros.core.parameters import by_name, expand
from spheroplat_ros.core.realtime import (
    CONTROL_EXECUTOR_PRIORITY,
    CYCLE_CPU_PARAMETERS,
    RT_PARAMETERS,
)
from spheroplat_ros.core.sim.drive import (
    CLEAR_FAULTS,
    MOTOR_LIMIT_PARAMETERS,
    SIM_JOINT_PARAMETERS,
    SIM_PARAMETERS,
    FaultKind,
)
from spheroplat_ros.core.sim.drives import SimulatedDrives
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

#: The value of ``sim.<joint>.inject_fault`` that ends the lasting injected faults.
CLEAR = CLEAR_FAULTS
#: Parameters, by name (values: config/platform.yaml, which holds every one of them).
#: Only the fault injection may change at run time.
PARAMETERS = by_name(
    (
        *CAN_BUS_PARAMETERS,
        *SIM_PARAMETERS,
        *RT_PARAMETERS,
        *CYCLE_CPU_PARAMETERS,
        *expand(
            (
                *DRIVE_NODE_ID_PARAMETERS,
                *SCALING_PARAMETERS,
                *MOTOR_LIMIT_PARAMETERS,
                *DEVICE_PARAMETERS,
                *SIM_JOINT_PARAMETERS,
            ),
            ACTIVE_JOINTS,
        ),
    )
)


class SimDriveNode(Node):
    """Simulated drives on a CAN bus; ``bus`` may be injected (tests, in-process demos)."""

    def __init__(self, bus: can.BusABC | None = None, **kwargs: Any) -> None:
        super().__init__('sim_drive', **kwargs)
        guard_parameter_services(self)  # a request of no known type: refused, not a crash
        logging_bridge.install(self, 'spheroplat_ros.core.sim')
        # The specs say all there is to check here (choices of inject_fault, sim.joints).
        self.add_on_set_parameters_callback(lambda changes: check(PARAMETERS, changes))
        self.add_post_set_parameters_callback(self._apply_parameters)
        params = declare(self, PARAMETERS.values())
        joints = list(params['sim.joints'])

        self._owns_bus = bus is None
        self._bus = (
            bus
            if bus is not None
            else open_bus(
                str(params['can.interface']),
                str(params['can.channel']),
                receive_own_messages=False,
            )
        )
        self.drives = SimulatedDrives.from_parameters(self._bus, params, joints)
        for joint in joints:
            for kind in FaultKind:
                self.create_service(
                    Trigger, f'~/{joint}/inject_{kind.value}', self._injector(joint, kind)
                )
            self.create_service(Trigger, f'~/{joint}/clear_faults', self._injector(joint, None))
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(float(params['sim.diagnostic_period']), self._publish_diagnostics)
        grant = self.drives.start(priority=int(params['rt.priority']))
        nodes = ', '.join(f'{j} (node {self.drives[j].node_id})' for j in joints)
        self.get_logger().info(
            f'simulating {nodes} on {params["can.interface"]}:{params["can.channel"]}'
        )
        log_grant(self.get_logger(), grant, 'the drives thread')

    # ------------------------------------------------------------------ parameters
    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        drives = getattr(self, 'drives', None)
        for parameter in parameters:
            # Only sim.<joint>.inject_fault acts; any other name (use_sim_time has no
            # '.') passes by: an IndexError here ended the node's spin (issue 9).
            parts = parameter.name.split('.')
            joint = parts[1] if len(parts) == 3 else ''
            if (
                drives is None
                or not parameter.name.endswith('.inject_fault')
                or joint not in drives.drives
                or not parameter.value
            ):
                continue
            self._inject(joint, None if parameter.value == CLEAR else FaultKind(parameter.value))

    # ------------------------------------------------------------------ faults
    def _inject(self, joint: str, kind: FaultKind | None) -> str:
        if kind is None:
            self.drives.clear_injected_faults(joint)
            message = f'{joint}: injected faults cleared'
            self.get_logger().warning(message)
        else:
            self.drives.inject_fault(joint, kind)  # which the core logs
            message = f'{joint}: injected {kind.value}'
        return message

    def _injector(self, joint: str, kind: FaultKind | None) -> Any:
        def serve(_request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            response.message = self._inject(joint, kind)
            response.success = True
            return response

        return serve

    # ------------------------------------------------------------------ diagnostics
    @quiet_at_shutdown
    def _publish_diagnostics(self) -> None:
        statuses = []
        for joint, snap in self.drives.snapshot().items():
            status = DiagnosticStatus(
                name=f'{self.get_name()}: {joint}',
                hardware_id=f'node {self.drives[joint].node_id}',
            )
            faulted = snap.state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE)
            status.level = (
                DiagnosticStatus.WARN if faulted or snap.injected else DiagnosticStatus.OK
            )
            status.message = (
                f'{snap.state.value}, NMT '
                f'{snap.nmt_state.name if snap.nmt_state is not None else "booting"}'
            )
            status.values = [
                KeyValue(key='statusword', value=f'0x{snap.statusword:04X}'),
                KeyValue(key='position (counts)', value=str(snap.position_counts)),
                KeyValue(
                    key='following error (counts)', value=f'{snap.following_error_counts:.0f}'
                ),
                KeyValue(key='error code', value=f'0x{snap.error_code:04X}'),
                KeyValue(key='injected', value=','.join(sorted(snap.injected)) or '-'),
            ]
            statuses.append(status)
        array = DiagnosticArray(status=statuses)
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def destroy_node(self) -> None:
        """Stop the drives' thread, release a bus the node opened, then the node."""
        drives = getattr(self, 'drives', None)
        if drives is not None:
            drives.close()
        if getattr(self, '_owns_bus', False):
            self._bus.shutdown()
        logging_bridge.remove(self)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run spheroplat_ros sim_drive``."""
    publish_asynchronously()  # before rclpy.init: realtime_log.PUBLICATION_MODE
    init_node_process(args)  # nodes/shutdown: rclpy's signal handlers off
    node = SimDriveNode()
    wake_for_signals(node)
    try:
        # before the executor's threads start; real-time, on rt.cpu beside the driver
        claim_process_priority(node, CONTROL_EXECUTOR_PRIORITY, cycle_cpu=True)
        spin_until_shutdown(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # before the spin: during the scheduling claim
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

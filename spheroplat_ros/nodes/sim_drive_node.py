"""``ros2 run spheroplat_ros sim_drive``: the platform's two CiA 402 drives, simulated.

    ros2 run spheroplat_ros sim_drive --ros-args --params-file config/platform.yaml

overridable as usual, e.g. ``... --params-file config/platform.yaml -p can.channel:=vcan1
-p drives.yaw.node_id:=5``.

Puts one simulated drive per joint of ``sim.joints`` (default yaw and crank) on the bus
``can.interface`` / ``can.channel`` names (vcan0 by default; ``virtual`` works for
in-process demos and tests), with the node ids, scaling and motor limits of the
``drives.*`` parameters and the model constants of ``sim.*``. The drives themselves
(:mod:`spheroplat_ros.core.sim.sim_drive`) run in their own thread on the real clock; this
node only builds them from the parameters and offers fault injection:

* services (std_srvs/Trigger) ``~/<joint>/inject_<kind>`` for every kind of
  :class:`~spheroplat_ros.core.sim.sim_drive.FaultKind` (``emcy``, ``following_error``,
  ``jam``, ``heartbeat_silence``, ``tpdo_silence``) and ``~/<joint>/clear_faults``,
  e.g. ``ros2 service call /sim_drive/yaw/inject_emcy std_srvs/srv/Trigger``;
* or the parameter ``sim.<joint>.inject_fault``: set it to a kind (or ``clear``), e.g.
  ``ros2 param set /sim_drive sim.crank.inject_fault heartbeat_silence``.

It publishes each drive's NMT and CiA 402 state, position and following error on
``/diagnostics`` every ``sim.diagnostic_period`` s.
"""

from __future__ import annotations

import math
from typing import Any

import can
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from spheroplat_ros.core.can.can_bus import open_bus
from spheroplat_ros.core.can.cia402 import Cia402State
from spheroplat_ros.core.can.pdo import I32_MAX, I32_MIN
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS
from spheroplat_ros.core.realtime import (
    CONTROL_EXECUTOR_PRIORITY,
    PRIORITY_RANGE_OR_OFF,
    RT_PRIORITY_DESCRIPTION,
)
from spheroplat_ros.core.sim.sim_drive import FaultKind, SimulatedDrives
from spheroplat_ros.nodes import logging_bridge
from spheroplat_ros.nodes.realtime_log import claim_process_priority, log_grant
from spheroplat_ros.nodes.shutdown import quiet_at_shutdown, spin_until_shutdown

#: The value of ``sim.<joint>.inject_fault`` that ends the lasting injected faults.
CLEAR = 'clear'


def _range(low: float, high: float, integer: bool = False) -> dict[str, Any]:
    if integer:
        return {'integer_range': [IntegerRange(from_value=int(low), to_value=int(high),
                                               step=1)]}
    return {'floating_point_range': [FloatingPointRange(from_value=float(low),
                                                        to_value=float(high), step=0.0)]}


def _joint_parameters(joint: str) -> dict[str, tuple[str, dict[str, Any], bool]]:
    return {
        f'drives.{joint}.node_id': ('CANopen node id', _range(1, 127, True), True),
        f'drives.{joint}.counts_per_rev': ('motor encoder counts per motor revolution',
                                           _range(1, I32_MAX, True), True),
        f'drives.{joint}.gear_ratio': ('motor revolutions per joint revolution',
                                       _range(1e-6, 1e6), True),
        f'drives.{joint}.direction': ('+1 or -1: sign of the motor count for a positive angle',
                                      _range(-1, 1, True), True),
        f'drives.{joint}.zero_offset': ('counts at joint angle 0',
                                        _range(I32_MIN, I32_MAX, True), True),
        f'drives.{joint}.max_velocity': ('rad/s at the joint: the motor velocity limit',
                                         _range(1e-6, 1e3), True),
        f'drives.{joint}.max_acceleration': ('rad/s² at the joint: the torque limit',
                                             _range(1e-6, 1e5), True),
        f'sim.{joint}.initial_position': ('rad at the joint: where the encoder starts',
                                          _range(-1e3, 1e3), True),
        f'sim.{joint}.inject_fault': (
            f"set to inject a fault: {', '.join(k.value for k in FaultKind)}; "
            f"'{CLEAR}' ends the lasting ones", {}, False),
    }


#: Parameters: name -> (description, descriptor ranges, read_only). Values and defaults
#: come from config/platform.yaml, which holds every one of them.
_PARAMETERS: dict[str, tuple[str, dict[str, Any], bool]] = {
    'can.interface': ('python-can interface: socketcan, or virtual (in-process only)', {},
                      True),
    'can.channel': ('CAN channel, e.g. vcan0 (default) or can0', {}, True),
    'sim.joints': ('joints to simulate, a drive each (yaw, crank)', {}, True),
    'sim.boot_delay': ('s, power-on / NMT reset to the boot-up message', _range(0.0, 60.0),
                       True),
    'sim.position_gain': ('1/s, the position loop gain', _range(1e-3, 1e4), True),
    'sim.velocity_time_constant': ('s, lag of the velocity loop', _range(1e-5, 1.0), True),
    'sim.velocity_feedforward': ('0..1, velocity feed-forward of the position loop',
                                 _range(0.0, 1.0), True),
    'sim.integration_step': ('s, motor model time step', _range(1e-5, 0.01), True),
    'sim.diagnostic_period': ('s, period of /diagnostics', _range(0.05, 60.0), True),
    'rt.priority': (RT_PRIORITY_DESCRIPTION, _range(*PRIORITY_RANGE_OR_OFF, True), True),
    **{name: spec for joint in ACTIVE_JOINTS for name, spec in _joint_parameters(joint).items()},
}


class SimDriveNode(Node):
    """Simulated drives on a CAN bus; ``bus`` may be injected (tests, in-process demos)."""

    def __init__(self, bus: can.BusABC | None = None, **kwargs: Any) -> None:
        super().__init__('sim_drive', **kwargs)
        logging_bridge.install(self, 'spheroplat_ros.core.sim')
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        defaults = load_parameters()
        for name, (text, ranges, read_only) in _PARAMETERS.items():
            if name not in defaults:
                raise KeyError(f'{name} is missing from the shipped config/platform.yaml')
            self.declare_parameter(name, defaults[name], ParameterDescriptor(
                name=name, description=text, read_only=read_only, **ranges))
        params = {name: self.get_parameter(name).value for name in _PARAMETERS}
        joints = list(params['sim.joints'])

        self._owns_bus = bus is None
        self._bus = bus if bus is not None else open_bus(
            str(params['can.interface']), str(params['can.channel']),
            receive_own_messages=False)
        self.drives = SimulatedDrives.from_parameters(self._bus, params, joints)
        for joint in joints:
            for kind in FaultKind:
                self.create_service(Trigger, f'~/{joint}/inject_{kind.value}',
                                    self._injector(joint, kind))
            self.create_service(Trigger, f'~/{joint}/clear_faults', self._injector(joint, None))
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(float(params['sim.diagnostic_period']), self._publish_diagnostics)
        grant = self.drives.start(priority=int(params['rt.priority']))
        nodes = ', '.join(f'{j} (node {self.drives[j].node_id})' for j in joints)
        self.get_logger().info(
            f"simulating {nodes} on {params['can.interface']}:{params['can.channel']}")
        log_grant(self.get_logger(), grant, 'the drives thread')

    # ------------------------------------------------------------------ parameters
    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        kinds = [k.value for k in FaultKind] + [CLEAR]
        for parameter in parameters:
            name, value = parameter.name, parameter.value
            if name.endswith('.inject_fault') and value not in [*kinds, '']:
                return SetParametersResult(
                    successful=False, reason=f"{name}: one of {', '.join(kinds)} (or '')")
            if name.endswith('.direction') and value not in (1, -1):
                return SetParametersResult(successful=False, reason=f'{name} must be +1 or -1')
            if isinstance(value, float) and not math.isfinite(value):
                return SetParametersResult(successful=False, reason=f'{name} must be finite')
            if name in ('can.interface', 'can.channel') and not str(value):
                return SetParametersResult(successful=False, reason=f'{name} must not be empty')
            if name == 'sim.joints' and (not value or not set(value) <= set(ACTIVE_JOINTS)):
                return SetParametersResult(
                    successful=False, reason=f"sim.joints: some of {', '.join(ACTIVE_JOINTS)}")
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        drives = getattr(self, 'drives', None)
        for parameter in parameters:
            joint = parameter.name.split('.')[1]
            if drives is None or not parameter.name.endswith('.inject_fault') \
                    or joint not in drives.drives or not parameter.value:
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
            status = DiagnosticStatus(name=f'sim_drive: {joint}',
                                      hardware_id=f'node {self.drives[joint].node_id}')
            faulted = snap.state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE)
            status.level = DiagnosticStatus.WARN if faulted or snap.injected \
                else DiagnosticStatus.OK
            status.message = f"{snap.state.value}, NMT " \
                f"{snap.nmt_state.name if snap.nmt_state is not None else 'booting'}"
            status.values = [
                KeyValue(key='statusword', value=f'0x{snap.statusword:04X}'),
                KeyValue(key='position (counts)', value=str(snap.position_counts)),
                KeyValue(key='following error (counts)',
                         value=f'{snap.following_error_counts:.0f}'),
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
    rclpy.init(args=args)
    node = SimDriveNode()
    try:
        claim_process_priority(node, CONTROL_EXECUTOR_PRIORITY)  # before the executor's threads
        spin_until_shutdown(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # before the spin: during the scheduling claim
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

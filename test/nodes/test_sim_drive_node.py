"""The sim_drive node in-process: a virtual bus injected, a private rclpy context, a
client node calling its services and a python-can master watching the bus. The private
rclpy ``context`` fixture is test/nodes/conftest.py's."""

import itertools
import time

import can
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from spheroplat_ros.core.can import pdo
from spheroplat_ros.core.can.canopen_ids import CobFunction, split_cob_id
from spheroplat_ros.core.sim.drive import FaultKind
from spheroplat_ros.nodes.sim_drive_node import SimDriveNode

_channels = itertools.count()
DEADLINE = 20.0  # s: a safety net against a hang, not a timing check


class Harness:
    def __init__(self, context, **overrides):
        channel = f'sim-node-test-{next(_channels)}'
        self.node_bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
        self.master = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        self.node = SimDriveNode(bus=self.node_bus, context=context, parameter_overrides=params)
        self.client = rclpy.create_node('sim_drive_test_client', context=context)
        self.diagnostics = []
        self.client.create_subscription(
            DiagnosticArray, '/diagnostics', self.diagnostics.append, 10
        )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client)
        self.frames: list[can.Message] = []

    def spin_until(self, condition):
        end = time.monotonic() + DEADLINE
        while not condition():
            assert time.monotonic() < end, 'timed out'
            self.executor.spin_once(timeout_sec=0.02)
            while (msg := self.master.recv(0.0)) is not None:
                self.frames.append(msg)

    def frames_of(self, function):
        return [
            (split_cob_id(m.arbitration_id)[1], m)
            for m in self.frames
            if split_cob_id(m.arbitration_id)[0] is function
        ]

    def call(self, service):
        client = self.client.create_client(Trigger, service)
        self.spin_until(client.service_is_ready)
        future = client.call_async(Trigger.Request())
        self.spin_until(future.done)
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.client.destroy_node()
        self.master.shutdown()
        self.node_bus.shutdown()


@pytest.fixture
def harness(context):
    h = Harness(context, **{'sim.diagnostic_period': 0.1})
    yield h
    h.close()


def test_boots_both_drives_with_the_parameters_node_ids(harness):
    harness.spin_until(lambda: len(harness.frames_of(CobFunction.HEARTBEAT)) >= 2)
    boot = sorted((n, bytes(m.data)) for n, m in harness.frames_of(CobFunction.HEARTBEAT))
    assert boot == [(1, b'\x00'), (2, b'\x00')]
    harness.spin_until(lambda: harness.diagnostics)
    names = [s.name for s in harness.diagnostics[-1].status]
    assert names == ['sim_drive: yaw', 'sim_drive: crank']


def test_fault_injection_services(harness):
    harness.spin_until(lambda: len(harness.frames_of(CobFunction.HEARTBEAT)) >= 2)
    names = {name for name, _types in harness.client.get_service_names_and_types()}
    for joint in ('yaw', 'crank'):
        for kind in FaultKind:
            assert f'/sim_drive/{joint}/inject_{kind.value}' in names
        assert f'/sim_drive/{joint}/clear_faults' in names
    response = harness.call('/sim_drive/crank/inject_emcy')
    assert response.success and 'crank' in response.message
    harness.spin_until(lambda: harness.frames_of(CobFunction.EMCY))
    ((node_id, msg),) = harness.frames_of(CobFunction.EMCY)
    assert node_id == 2 and pdo.decode_emcy(msg.data).error_code == 0x2310
    assert harness.call('/sim_drive/crank/inject_jam').success
    assert FaultKind.JAM in harness.node.drives['crank'].injected
    assert harness.call('/sim_drive/crank/clear_faults').success
    assert not harness.node.drives['crank'].injected


def test_fault_injection_parameter(harness):
    node = harness.node
    (result,) = node.set_parameters([Parameter('sim.yaw.inject_fault', value='smoke')])
    assert not result.successful
    (result,) = node.set_parameters([Parameter('sim.yaw.inject_fault', value='heartbeat_silence')])
    assert result.successful
    assert node.drives['yaw'].injected == {FaultKind.HEARTBEAT_SILENCE}
    node.set_parameters([Parameter('sim.yaw.inject_fault', value='clear')])
    assert node.drives['yaw'].injected == set()
    # Read-only configuration cannot change under running drives.
    (result,) = node.set_parameters([Parameter('drives.yaw.node_id', value=9)])
    assert not result.successful


def test_overrides_and_one_joint(context):
    h = Harness(context, **{'sim.joints': ['crank'], 'drives.crank.node_id': 12})
    try:
        h.spin_until(lambda: h.frames_of(CobFunction.HEARTBEAT))
        assert [n for n, _m in h.frames_of(CobFunction.HEARTBEAT)] == [12]
        assert list(h.node.drives.drives) == ['crank']
    finally:
        h.close()
    bus = can.Bus(interface='virtual', channel='unused')
    try:
        with pytest.raises(rclpy.exceptions.InvalidParameterValueException, match=r'sim\.joints'):
            SimDriveNode(
                bus=bus,
                context=context,
                parameter_overrides=[Parameter('sim.joints', value=['pitch'])],
            )
    finally:
        bus.shutdown()

"""The driver node in-process: a private rclpy context, a virtual bus injected, the
simulated drives on the same channel (their own thread, the real clock), a client node
driving the lifecycle, publishing setpoints, calling the services, reading diagnostics."""

import itertools
import threading
import time

import can
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter
from reliability_campaign import record
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from spheroplat_ros.core.can.cia402 import Cia402State
from spheroplat_ros.core.can.pdo import decode_rpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.driver.status import MasterPhase
from spheroplat_ros.core.driver.supervision import FaultCause
from spheroplat_ros.core.sim.drive import FaultKind
from spheroplat_ros.core.sim.drives import SimulatedDrives
from spheroplat_ros.nodes.driver_node import PARAMETERS, DriverNode
from spheroplat_ros.nodes.executor import QueueOnceMultiThreadedExecutor

_channels = itertools.count()
THIS = 'test/nodes/test_driver_node.py'
DEADLINE = 20.0  # s: a safety net against a hang, not a timing check


class Harness:
    def __init__(self, context, **overrides):
        channel = f'driver-node-test-{next(_channels)}'
        params = load_parameters()
        params.update({'can.interface': 'virtual', 'can.channel': channel})
        self.sim_bus = can.Bus(interface='virtual', channel=channel)
        self.spy = can.Bus(interface='virtual', channel=channel)
        self.drives = SimulatedDrives.from_parameters(self.sim_bus, params)
        # Real-time like the driver's own threads (rt.priority), as in the sim_drive node.
        self.drives.start(priority=int(params['rt.priority']))
        use_bcm = overrides.get('driver.use_bcm_sync', False)
        self.node_bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=use_bcm)
        # The SYNC comes from Python here (a ROS timer, or python-can's periodic thread on
        # the virtual bus) and the simulated drives are a Python thread of this process:
        # either may be late by tens of ms on a loaded 2-core host. At full speed that is
        # a following error the default windows (~0.019 rad) trip on, 3 cycles are too
        # few for the drives' TPDO1s, and a 0.3 s heartbeat (0.9 s consumer timeout) was
        # seen to starve under a full suite run (EMCY 0x8130). The rules themselves are
        # tested deterministically in test/core. A 20 ms cycle: at 4 ms on rclpy's
        # MultiThreadedExecutor this test's own publishing thread was starved (setpoints
        # 150 ms apart: the watchdog rightly fired); that was rclpy#1452 (nodes/executor.py).
        # On the queue-once executor, 4 ms with the shipped windows still tripped the
        # simulated drive's following error once in 10 runs (53356 counts, its thread late).
        overrides = {
            'can.interface': 'virtual',
            'can.channel': channel,
            'can.cycle_period': 0.02,
            'driver.use_bcm_sync': use_bcm,
            'driver.diagnostics_period': 0.1,
            'can.tpdo_missing_cycles': 25,
            'can.master_heartbeat_period': 1.0,
            'can.drive_heartbeat_period': 1.0,
            'drives.yaw.following_error_window': 200000,
            'drives.crank.following_error_window': 400000,
            **overrides,
        }
        self.node = DriverNode(
            bus=self.node_bus,
            context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )
        self.client = rclpy.create_node('driver_test_client', context=context)
        self.diagnostics: list[DiagnosticArray] = []
        self.client.create_subscription(
            DiagnosticArray, '/diagnostics', self.diagnostics.append, 10
        )
        self.setpoints = self.client.create_publisher(JointState, 'platform/setpoint', 10)
        self.executor = QueueOnceMultiThreadedExecutor(num_threads=4, context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client)
        self._spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self._spinner.start()

    def wait(self, condition, what='condition'):
        end = time.monotonic() + DEADLINE
        while not condition():
            assert time.monotonic() < end, f'timed out waiting for {what}'
            time.sleep(0.01)

    def _call(self, srv_type, name, request):
        client = self.client.create_client(srv_type, name)
        self.wait(client.service_is_ready, f'service {name}')
        future = client.call_async(request)
        self.wait(future.done, f'{name} answer')
        return future.result()

    def call(self, service):
        return self._call(Trigger, service, Trigger.Request())

    def transition(self, transition_id):
        return self._call(
            ChangeState,
            'driver/change_state',
            ChangeState.Request(transition=Transition(id=transition_id)),
        ).success

    def state(self):
        return self._call(GetState, 'driver/get_state', GetState.Request()).current_state.id

    def publish(self, names, positions, velocities=()):
        self.setpoints.publish(
            JointState(name=list(names), position=list(positions), velocity=list(velocities))
        )

    def stream_until(self, yaw, crank, condition, what):
        """Publish a setpoint every 10 ms until ``condition()`` (no timing asserted)."""
        end = time.monotonic() + DEADLINE
        while not condition():
            assert time.monotonic() < end, f'timed out waiting for {what}'
            self.publish(['yaw', 'crank'], [yaw, crank])
            time.sleep(0.01)

    def at(self, yaw, crank, tolerance=0.005):
        positions = [d.position for d in self.status().drives]
        return abs(positions[0] - yaw) < tolerance and abs(positions[1] - crank) < tolerance

    def status(self):
        return self.node.master.status()

    def last_diagnostics(self):
        self.wait(lambda: self.diagnostics, 'diagnostics')
        return {s.name: s for s in self.diagnostics[-1].status}

    def close(self):
        self.executor.shutdown()
        self._spinner.join(timeout=5)
        self.node.destroy_node()
        self.client.destroy_node()
        self.drives.close()
        for bus in (self.node_bus, self.sim_bus, self.spy):
            bus.shutdown()


@pytest.fixture
def harness(context):
    h = Harness(context)
    yield h
    h.close()


def activate(h):
    assert h.transition(Transition.TRANSITION_CONFIGURE)
    assert h.state() == State.PRIMARY_STATE_INACTIVE
    assert h.transition(Transition.TRANSITION_ACTIVATE)
    assert h.state() == State.PRIMARY_STATE_ACTIVE


def test_every_parameter_is_declared_with_a_description(harness):
    for name in PARAMETERS:
        descriptor = harness.node.describe_parameter(name)
        assert descriptor.description, name
    assert harness.node.describe_parameter('can.channel').read_only
    assert not harness.node.describe_parameter('driver.setpoint_timeout').read_only


def test_a_bad_parameter_is_refused(harness):
    result = harness.node.set_parameters([Parameter('driver.setpoint_timeout', value=0.0001)])
    assert not result[0].successful
    result = harness.node.set_parameters([Parameter('driver.setpoint_timeout', value=0.2)])
    assert result[0].successful


def test_lifecycle_follow_setpoints_deactivate_cleanup(harness):
    h = harness
    assert h.last_diagnostics()['driver: bus'].message == 'unconfigured'
    activate(h)
    for joint in ('yaw', 'crank'):
        assert h.drives[joint].state is Cia402State.OPERATION_ENABLED
    h.stream_until(0.2, -0.05, lambda: h.at(0.2, -0.05), 'the setpoint reached')
    assert h.node.master.faults == ()
    diag = h.last_diagnostics()
    assert set(diag) == {'driver: bus', 'driver: yaw', 'driver: crank'}
    values = {kv.key: kv.value for kv in diag['driver: yaw'].values}
    assert values['CiA 402 state'] == 'operation enabled'
    assert values['NMT state'] == 'operational'
    assert diag['driver: bus'].message.startswith('active')
    assert h.transition(Transition.TRANSITION_DEACTIVATE)
    assert h.drives['yaw'].state is Cia402State.SWITCH_ON_DISABLED
    assert h.transition(Transition.TRANSITION_CLEANUP)
    assert h.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert h.node.master is None
    assert h.node._cycle is None  # the cycle thread stopped with the cleanup
    # Configured again, a new cycle thread cycles: the drives follow.
    activate(h)
    h.stream_until(-0.1, 0.05, lambda: h.at(-0.1, 0.05), 'the setpoint reached again')
    assert h.node.master.faults == ()


def test_malformed_setpoints_are_refused_and_the_watchdog_ramps_home(harness):
    h = harness
    activate(h)
    h.stream_until(0.3, 0.0, lambda: h.at(0.3, 0.0), 'the setpoint reached')
    start = time.monotonic()
    while time.monotonic() - start < 0.5:
        h.publish(['yaw', 'crank'], [float('nan'), 0.0])
        h.publish(['yaw'], [5.0])
        time.sleep(0.01)
    h.wait(lambda: abs(h.status().drives[0].position) < 1e-3, 'yaw back at neutral')
    assert not h.status().setpoint_fresh
    assert h.node.master.faults == ()


def test_halt_then_recover_through_the_services(harness):
    h = harness
    activate(h)
    response = h.call('driver/halt')
    assert response.success
    h.wait(lambda: h.drives['yaw'].state is Cia402State.QUICK_STOP_ACTIVE, 'quick stop')
    assert h.node.master.faults[0].cause is FaultCause.HALT_REQUESTED
    response = h.call('driver/recover')
    assert response.success, response.message
    assert 'halt requested' in response.message
    assert h.node.master.phase is MasterPhase.ENABLED
    assert h.call('driver/init').message == 'already initialised: operation enabled'


def test_emcy_shows_in_diagnostics_and_needs_recover(harness):
    h = harness
    activate(h)
    h.drives.inject_fault('crank', FaultKind.EMCY)
    h.wait(lambda: h.node.master.faults, 'the EMCY fault')
    h.wait(
        lambda: (
            'driver: crank' in h.last_diagnostics()
            and h.last_diagnostics()['driver: crank'].level == DiagnosticStatus.ERROR
        ),
        'an ERROR diagnostic',
    )
    values = {kv.key: kv.value for kv in h.last_diagnostics()['driver: crank'].values}
    assert '0x2310' in values['fault'] and '0x2310' in values['last EMCY']
    assert not h.call('driver/init').success  # init does not clear a latched fault
    assert h.call('driver/recover').success
    assert h.drives['crank'].state is Cia402State.OPERATION_ENABLED


def test_autostart_and_kernel_style_periodic_sync(context):
    h = Harness(
        context,
        **{'driver.autostart': True, 'driver.use_bcm_sync': True, 'can.tpdo_missing_cycles': 100},
    )
    try:
        h.wait(
            lambda: h.node.master is not None and h.node.master.phase is MasterPhase.ENABLED,
            'autostart',
        )
        h.stream_until(-0.1, 0.05, lambda: h.at(-0.1, 0.05), 'the setpoint reached')
        rpdo = [
            decode_rpdo1(m.data)
            for m in iter(lambda: h.spy.recv(0.0), None)
            if m.arbitration_id == 0x201
        ]
        assert h.node.master.faults == ()
        assert rpdo and {r.controlword for r in rpdo[-10:]} == {0x0F}
    finally:
        h.close()


def test_a_failed_activation_leaves_the_drives_disabled(harness):
    h = harness
    assert h.transition(Transition.TRANSITION_CONFIGURE)
    h.drives.inject_fault('yaw', FaultKind.TPDO_SILENCE)
    assert not h.transition(Transition.TRANSITION_ACTIVATE)
    assert h.state() == State.PRIMARY_STATE_INACTIVE
    assert not h.node.master.cycling
    assert h.drives['crank'].state is not Cia402State.OPERATION_ENABLED
    h.drives.clear_injected_faults('yaw')
    response = h.call('driver/recover')  # inactive: clears, does not enable
    assert response.success, response.message
    assert h.drives['crank'].state is not Cia402State.OPERATION_ENABLED
    activate_again = h.transition(Transition.TRANSITION_ACTIVATE)
    assert activate_again and h.node.master.phase is MasterPhase.ENABLED


# ---------------------------------------------------------------------------- lifecycle requests
#: The transitions each primary state offers, from the ROS 2 node lifecycle design
#: (design.ros2.org/articles/node_lifecycle.html) in lifecycle_msgs' ids: the reference
#: the guard is checked against, not the state machine it reads.
OFFERED = {
    State.PRIMARY_STATE_UNCONFIGURED: {
        Transition.TRANSITION_CONFIGURE,
        Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
    },
    State.PRIMARY_STATE_INACTIVE: {
        Transition.TRANSITION_CLEANUP,
        Transition.TRANSITION_ACTIVATE,
        Transition.TRANSITION_INACTIVE_SHUTDOWN,
    },
    State.PRIMARY_STATE_ACTIVE: {
        Transition.TRANSITION_DEACTIVATE,
        Transition.TRANSITION_ACTIVE_SHUTDOWN,
    },
    State.PRIMARY_STATE_FINALIZED: set(),
}
OFFERED_LABELS = {
    State.PRIMARY_STATE_UNCONFIGURED: {'configure', 'shutdown'},
    State.PRIMARY_STATE_INACTIVE: {'cleanup', 'activate', 'shutdown'},
    State.PRIMARY_STATE_ACTIVE: {'deactivate', 'shutdown'},
    State.PRIMARY_STATE_FINALIZED: set(),
}
#: (primary state, the transition that leaves it) from unconfigured to finalized: every
#: primary state once, in the order a node goes through them.
THROUGH_EVERY_STATE = [
    (State.PRIMARY_STATE_UNCONFIGURED, Transition.TRANSITION_CONFIGURE),
    (State.PRIMARY_STATE_INACTIVE, Transition.TRANSITION_ACTIVATE),
    (State.PRIMARY_STATE_ACTIVE, Transition.TRANSITION_ACTIVE_SHUTDOWN),
    (State.PRIMARY_STATE_FINALIZED, None),
]
LABELS = {'configure', 'cleanup', 'activate', 'deactivate', 'shutdown'}
FOREIGN_LABELS = ['ACTIVATE', 'unconfigured_shutdown', 'on_configure', 'x' * 1000, 'ü', ' ']


def change_state_all(h, transitions, batch=8):
    """Send every request (a few at a time: the service keeps 10); return the answers."""
    client = h.client.create_client(ChangeState, 'driver/change_state')
    h.wait(client.service_is_ready, 'driver/change_state')
    answers = []
    for start in range(0, len(transitions), batch):
        futures = [
            client.call_async(ChangeState.Request(transition=t))
            for t in transitions[start : start + batch]
        ]
        h.wait(lambda: all(f.done() for f in futures), 'the answers')  # noqa: B023
        answers += [f.result().success for f in futures]
    return answers


def test_every_transition_a_state_does_not_offer_is_refused_and_the_node_lives_on(harness):
    # rclpy 7.1.6 raised out of the service callback for any of these, which ended the
    # spin (nodes/lifecycle_guard.py): every id 0..255 and label, in every primary state.
    h = harness
    for state, onward in THROUGH_EVERY_STATE:
        assert h.state() == state
        invalid = [Transition(id=i) for i in range(256) if i not in OFFERED[state]]
        invalid += [Transition(label=t) for t in sorted(LABELS - OFFERED_LABELS[state])]
        invalid += [Transition(label=t) for t in FOREIGN_LABELS]
        refused_before = h.node.refused_transitions
        answers = change_state_all(h, invalid)
        assert not any(answers), state
        assert h.node.refused_transitions - refused_before == len(invalid)
        assert h.state() == state  # nothing moved, and the node still answers
        assert h.node.available_transitions().keys() == OFFERED[state]
        if onward is not None:
            assert h.transition(onward)
    assert h.drives['yaw'].state is not Cia402State.OPERATION_ENABLED  # shut down: disabled
    record(
        'driver/change_state: every transition id 0-255 and label, valid or not, in every '
        'primary state',
        'an invalid one answered success: false with one throttled line; the node and its '
        'state unchanged (rclpy 7.1.6 ended the spin: lifecycle_guard.py)',
        'no motion',
        True,
        f'{THIS}::test_every_transition_a_state_does_not_offer_is_refused_and_the_node_lives_on',
    )


def test_services_and_diagnostics_follow_the_nodes_name_and_namespace(context):
    # Launched as another node in a namespace (two platforms on one ROS graph): its
    # services are <namespace>/<node>/init ..., like its lifecycle services, and its
    # statuses on the absolute /diagnostics are named '<node>: <what>'.
    from rclpy.executors import SingleThreadedExecutor

    bus = can.Bus(interface='virtual', channel=f'driver-node-test-{next(_channels)}')
    node = DriverNode(
        bus=bus,
        context=context,
        namespace='left',
        cli_args=['--ros-args', '-r', '__node:=rig_driver'],
        parameter_overrides=[Parameter('driver.diagnostics_period', value=0.1)],
    )
    listener = rclpy.create_node('diagnostics_listener', context=context)
    reports: list[DiagnosticArray] = []
    listener.create_subscription(DiagnosticArray, '/diagnostics', reports.append, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(listener)
    expected = {
        f'/left/rig_driver/{name}'
        for name in ('init', 'halt', 'recover', 'change_state', 'get_state')
    }
    try:
        end = time.monotonic() + DEADLINE
        while True:
            services = {name for name, _ in node.get_service_names_and_types()}
            if expected <= services and reports:
                break
            assert time.monotonic() < end, (sorted(services), reports)
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()
        bus.shutdown()
    assert not {s for s in services if s.startswith('/driver/')}
    assert [s.name for s in reports[-1].status] == ['rig_driver: bus']
    assert reports[-1].status[0].message == 'unconfigured'

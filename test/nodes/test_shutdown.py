"""Every publishing callback of the shipped nodes, run after the context shut down.

SIGINT/SIGTERM shut the context down from rclpy's signal handler, whichever callback is
running; a publish after that raises RCLError. Here the context is shut down for real
(rclpy.shutdown), then each callback that publishes is called: it must end quietly. The
same error with the context still up must be raised, not hidden.
"""

import itertools
import os
import signal

import can
import numpy as np
import pytest
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from std_msgs.msg import Int32

from spheroplat_ros.core.can.pdo import encode_tpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.nodes.cueing_node import CueingNode
from spheroplat_ros.nodes.drive_publisher_node import DrivePublisherNode
from spheroplat_ros.nodes.driver_node import DriverNode
from spheroplat_ros.nodes.shutdown import StopFlag, quiet_at_shutdown, spin_until_shutdown
from spheroplat_ros.nodes.sim_drive_node import SimDriveNode
from spheroplat_ros.nodes.state_node import StateNode

PARAMS = load_parameters()
_channels = itertools.count()


class Talker(rclpy.node.Node):
    def __init__(self, context):
        super().__init__('talker', context=context)
        self.publisher = self.create_publisher(Int32, 'talk', 1)
        self.sent = 0

    @quiet_at_shutdown
    def talk(self):
        self.publisher.publish(Int32(data=self.sent))
        self.sent += 1
        return 'talked'

    @quiet_at_shutdown
    def fail(self):
        raise _rclpy.RCLError('an error of the middleware')


def test_the_decorator_swallows_the_error_only_after_shutdown(context):
    talker = Talker(context)
    assert talker.talk() == 'talked'
    with pytest.raises(_rclpy.RCLError, match='middleware'):
        talker.fail()  # the context is up: a real failure, raised
    rclpy.shutdown(context=context)
    with pytest.raises(_rclpy.RCLError, match='context is invalid'):
        talker.publisher.publish(Int32())  # what the callbacks meet
    assert talker.talk() is None and talker.sent == 1
    assert talker.fail() is None
    talker.destroy_node()


def test_a_spin_ended_by_shutdown_ends_quietly_and_a_real_failure_is_raised(context):
    talker = Talker(context)

    def middleware_fails():
        raise _rclpy.RCLError('an error of the middleware')

    with pytest.raises(_rclpy.RCLError, match='middleware'):
        spin_until_shutdown(talker, middleware_fails)  # the context is up: raised
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(talker)
    rclpy.shutdown(context=context)
    # What rclpy 7.1's spin meets when a signal shut the context down between two turns:
    with pytest.raises(_rclpy.RCLError, match='context is not valid'):
        executor.spin_once(timeout_sec=0.01)
    spin_until_shutdown(talker, lambda: executor.spin_once(timeout_sec=0.01))  # quiet
    executor.shutdown()
    talker.destroy_node()


def _virtual_bus():
    return can.Bus(interface='virtual', channel=f'shutdown-test-{next(_channels)}')


def test_every_publishing_callback_ends_quietly_after_shutdown(context):
    buses = [_virtual_bus() for _ in range(3)]
    cueing = CueingNode(context=context)
    times = np.arange(0.0, 2.0, 0.01)
    drive = DrivePublisherNode(
        times,
        np.zeros((times.size, 3)),
        np.zeros((times.size, 3)),
        start_time_unix_s=0.0,
        period_s=0.01,
        context=context,
    )
    driver = DriverNode(bus=buses[0], context=context)
    sim = SimDriveNode(bus=buses[1], context=context)
    state = StateNode(bus=buses[2], context=context)
    nodes = [cueing, drive, driver, sim, state]
    # A whole drive cycle reaches the state node: it waits in its outbox for publishing.
    state._on_frame(
        can.Message(arbitration_id=0x080, data=b'', is_extended_id=False, timestamp=1.0)
    )
    for joint in ('yaw', 'crank'):
        node_id = int(PARAMS[f'drives.{joint}.node_id'])
        state._on_frame(
            can.Message(
                arbitration_id=0x180 + node_id,
                data=encode_tpdo1(0x1627, 1000),
                is_extended_id=False,
                timestamp=1.001,
            )
        )
    assert state.tracker_report()['cycles'] == '1'
    callbacks = [
        cueing._publish_due,
        drive._publish_due,
        driver._publish_diagnostics,
        sim._publish_diagnostics,
        state._publish_cycles,
        state._publish_markers,
        state._publish_diagnostics,
    ]
    try:
        rclpy.shutdown(context=context)
        for callback in callbacks:
            assert callback() is None, callback.__qualname__
        assert state.tracker_report()['cycles published'] == '0'
    finally:
        for node in nodes:
            node.destroy_node()
        for bus in buses:
            bus.shutdown()


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_stop_flag_takes_the_signal_without_raising_and_puts_the_old_handler_back(signum):
    before = signal.getsignal(signum)
    with StopFlag() as stop:
        assert not stop
        os.kill(os.getpid(), signum)  # handled in this thread before the next bytecode
        os.kill(os.getpid(), signal.SIGINT)  # a second signal: the first one says why
        assert stop and stop.signal == signal.Signals(signum).name
    assert signal.getsignal(signum) is before

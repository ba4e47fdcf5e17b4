"""The logging bridge in-process: the core's ``logging`` records reach a node's rclpy
logger, and so /rosout, once, at their severity; a driver fault is said exactly once."""

import logging
import os
import threading
import time

import pytest
import rclpy
from rcl_interfaces.msg import Log
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import LoggingSeverity
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from test_driver_node import Harness, activate

from spheroplat_ros.core.realtime import make_current_thread_realtime
from spheroplat_ros.core.sim.drive import FaultKind
from spheroplat_ros.nodes import logging_bridge

DEADLINE = 20.0  # s: a safety net against a hang, not a timing check
SETTLE = 0.5  # s: how long a second copy of a line is waited for
#: As rclpy's /rosout publisher offers it (reliable, transient local): nothing logged
#: before the subscription matched is missed.
ROSOUT_QOS = QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
DRIVE_MASTER = logging.getLogger('spheroplat_ros.core.driver.drive_master')
WASHOUT = logging.getLogger('spheroplat_ros.core.cueing.washout')


class Rosout:
    """Everything on /rosout of one context, collected by a node of its own."""

    def __init__(self, context, node=None):
        self.node = node or rclpy.create_node('rosout_listener', context=context)
        self.lines: list[Log] = []
        self.node.create_subscription(Log, '/rosout', self.lines.append, ROSOUT_QOS)

    def of(self, name, text=''):
        return [(m.level, m.msg) for m in self.lines if m.name == name and text in m.msg]


class Collected(logging.Handler):
    def __init__(self):
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        if record.name.startswith('spheroplat_ros'):
            self.records.append(record)


@pytest.fixture
def root_handler():
    """A handler on the root logger, as ``logging.basicConfig`` would put there."""
    handler = Collected()
    logging.getLogger().addHandler(handler)
    yield handler
    logging.getLogger().removeHandler(handler)


def spin_until(executor, condition, what):
    end = time.monotonic() + DEADLINE
    while not condition():
        assert time.monotonic() < end, f'timed out waiting for {what}'
        executor.spin_once(timeout_sec=0.02)


def settle(executor):
    end = time.monotonic() + SETTLE
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


def test_core_records_reach_the_node_logger_at_their_severity(context, root_handler):
    node = rclpy.create_node('bridge_test', context=context)
    node.get_logger().set_level(LoggingSeverity.DEBUG)
    rosout = Rosout(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(rosout.node)
    logging_bridge.install(node)
    try:
        assert logging_bridge.installed_nodes() == [node]
        DRIVE_MASTER.debug('a debug line %d', 1)
        DRIVE_MASTER.info('both drives in operation enabled')
        DRIVE_MASTER.warning('no setpoint for %.3f s', 0.25)
        DRIVE_MASTER.error('CAN send failed')
        DRIVE_MASTER.critical('a critical line')
        spin_until(executor, lambda: len(rosout.of('bridge_test')) >= 5, 'five lines')
        settle(executor)
        assert rosout.of('bridge_test') == [
            (Log.DEBUG, 'a debug line 1'),
            (Log.INFO, 'both drives in operation enabled'),
            (Log.WARN, 'no setpoint for 0.250 s'),
            (Log.ERROR, 'CAN send failed'),
            (Log.FATAL, 'a critical line'),
        ]
        # Said by the node only: no root handler printed them a second time.
        assert root_handler.records == []
    finally:
        logging_bridge.remove(node)
        node.get_logger().set_level(LoggingSeverity.UNSET)
        executor.shutdown()
        node.destroy_node()
        rosout.node.destroy_node()
    # Removed: the package's logger is as before, its records propagate again.
    assert logging_bridge.installed_nodes() == []
    assert logging.getLogger(logging_bridge.PACKAGE_LOGGER).propagate
    DRIVE_MASTER.warning('after the bridge')
    assert [r.getMessage() for r in root_handler.records] == ['after the bridge']


def test_below_the_node_level_nothing_is_built(context):
    node = rclpy.create_node('bridge_level_test', context=context)
    logging_bridge.install(node)  # the node logs at INFO, rclpy's default
    try:
        assert not DRIVE_MASTER.isEnabledFor(logging.DEBUG)
        assert DRIVE_MASTER.isEnabledFor(logging.INFO)
    finally:
        logging_bridge.remove(node)
        node.destroy_node()


def test_each_record_goes_to_one_node_the_one_that_claims_it(context):
    first = rclpy.create_node('bridge_first', context=context)
    driver = rclpy.create_node('bridge_driver', context=context)
    rosout = Rosout(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(rosout.node)
    logging_bridge.install(first)
    logging_bridge.install(driver, 'spheroplat_ros.core.driver')
    try:
        DRIVE_MASTER.info('a driver line')
        WASHOUT.info('a cueing line')
        spin_until(executor, lambda: len(rosout.lines) >= 2, 'two lines')
        settle(executor)
        assert rosout.of('bridge_driver') == [(Log.INFO, 'a driver line')]
        assert rosout.of('bridge_first') == [(Log.INFO, 'a cueing line')]
        logging_bridge.remove(first)  # the claiming node also takes the rest now
        WASHOUT.info('another cueing line')
        spin_until(executor, lambda: rosout.of('bridge_driver', 'another'), 'the line')
    finally:
        logging_bridge.remove(first)
        logging_bridge.remove(driver)
        executor.shutdown()
        for node in (first, driver, rosout.node):
            node.destroy_node()


def test_a_driver_fault_is_logged_once(context, capfd):
    # What rclpy's logger prints (its console output: rclpy writes the line and publishes
    # it on /rosout in one call), not /rosout itself: in a process that ran other driver
    # tests, a /rosout publisher of an earlier node named driver may still hold the name.
    h = Harness(context)
    printed = ''
    try:
        activate(h)
        h.drives.inject_fault('crank', FaultKind.EMCY)
        h.wait(lambda: h.node.master.faults, 'the EMCY fault')
        faults = h.node.master.faults

        def fault_lines():
            nonlocal printed
            captured = capfd.readouterr()
            printed += captured.out + captured.err
            return [ln for ln in printed.splitlines() if 'FAULT' in ln]

        try:
            h.wait(lambda: len(fault_lines()) >= len(faults), 'the FAULT lines')
        except AssertionError as exc:  # say what was printed, and to whom records go
            nodes = [(ref(), claims) for ref, claims in logging_bridge._HANDLER.nodes]
            raise AssertionError(
                f'{exc}; faults {faults}; printed {printed[-3000:]!r}; bridge nodes {nodes}; '
                f'listener {logging_bridge._HANDLER.listener}'
            ) from None
        time.sleep(SETTLE)
    finally:
        h.close()
    lines = fault_lines()
    # Once per fault, the core's line (it knows which fault stopped the drives), said by
    # the driver's logger at ERROR; not also by Python's last-resort handler on stderr.
    assert len(lines) == len(faults), lines
    for fault in faults:
        assert sum(f'FAULT {fault}' in ln for ln in lines) == 1, (fault, lines)
    assert all('[ERROR]' in ln and '[driver]: FAULT' in ln for ln in lines), lines
    assert lines[0].endswith(f'FAULT {faults[0]}: quick stop of both drives; recover clears it')
    assert 'EMCY 0x2310' in printed  # the core's other lines come through too


def test_the_listener_follows_the_scheduling_of_a_real_time_main(context):
    # The listener holds the interpreter lock inside rclpy: in a real-time node it runs
    # at its main()'s SCHED_FIFO level, so no ordinary process preempts it there.
    node = rclpy.create_node('bridge_scheduling_test', context=context)
    logging_bridge.install(node)
    seen = {}

    def a_real_time_main():
        grant = make_current_thread_realtime(1)
        seen['followed'] = logging_bridge.follow_scheduling()
        listener = logging_bridge._HANDLER.listener._thread.native_id
        seen['ours'] = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        seen['listener'] = (
            os.sched_getscheduler(listener),
            os.sched_getparam(listener).sched_priority,
        )
        seen['granted'] = not grant.refused

    try:
        main = threading.Thread(target=a_real_time_main)
        main.start()
        main.join(10)
        assert seen['followed']
        assert seen['listener'] == seen['ours']
        if seen['granted']:  # root here, and in CI; elsewhere both stay SCHED_OTHER
            assert seen['listener'] == (os.SCHED_FIFO, 1)
        DRIVE_MASTER.info('still delivered')
        logging_bridge.flush()
    finally:
        logging_bridge.remove(node)
        node.destroy_node()

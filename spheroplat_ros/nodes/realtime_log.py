"""One line in a node's log for what scheduling a thread got (core/realtime.py)."""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
from typing import Any

from spheroplat_ros.core.realtime import (
    RealtimeGrant,
    freeze_heap,
    make_process_realtime,
    pin_process_to_cpu,
)
from spheroplat_ros.nodes import logging_bridge


def log_grant(logger: Any, grant: RealtimeGrant | None, thread: str = 'a cycle thread') -> None:
    """Log ``grant``: info when granted or not asked for, a warning when refused."""
    if grant is None:
        logger.error(f'{thread} did not start')
    elif grant.refused:
        logger.warning(grant.describe())
    else:
        logger.info(grant.describe())


#: ``kill -USR1 <pid>`` prints every thread's Python stack to the node's stderr (its log).
#: faulthandler writes it from the C signal handler, so it answers even while a thread
#: holds the GIL or blocks in C: what a stalled cycle thread is waiting behind
#: (``tools/stall_watch.py`` sends it when the driver's SYNC stops).
STACK_DUMP_SIGNAL = signal.SIGUSR1


#: rmw_fastrtps's publication mode for a real-time node's process (its environment
#: variable; a user's own setting wins). Its default since Humble, SYNCHRONOUS, sends in
#: the publishing thread, and rclpy's publish holds the interpreter lock throughout:
#: beside busy loops the driver's SYNC stopped for 104 to 301 ms in 4 of 23 30 s demos,
#: every stack dump inside a gap (``tools/stall_watch.py``) showing a ``/diagnostics``
#: publish in Fast DDS's write and every other thread waiting for the lock. ASYNCHRONOUS
#: queues the sample and sends it from Fast DDS's own thread: 0 gaps in 12 such demos.
#: Other RMWs ignore it.
PUBLICATION_MODE = ('RMW_FASTRTPS_PUBLICATION_MODE', 'ASYNCHRONOUS')


def publish_asynchronously() -> None:
    """Ask rmw_fastrtps for :data:`PUBLICATION_MODE`; call it before ``rclpy.init``."""
    os.environ.setdefault(*PUBLICATION_MODE)


def enable_stack_dump() -> None:
    """Make :data:`STACK_DUMP_SIGNAL` dump every thread's stack (once per process)."""
    faulthandler.register(STACK_DUMP_SIGNAL, file=sys.stderr, all_threads=True)


def freeze_start_up(node: Any) -> None:
    """Freeze what the process has built so far, with one line in ``node``'s log.

    No full garbage collection walks these objects again
    (:func:`~spheroplat_ros.core.realtime.freeze_heap` says why).
    """
    node.get_logger().info(f'garbage collector: {freeze_heap()} objects of the start-up frozen')


def claim_process_priority(node: Any, executor_priority: int, cycle_cpu: bool = False) -> None:
    """In ``main()``: stack dumps on a signal, the heap frozen, the executor at SCHED_FIFO.

    The scheduling only when ``rt.priority`` is on (``executor_priority``). See
    :data:`spheroplat_ros.core.realtime.CONTROL_EXECUTOR_PRIORITY` for why the rest of
    the process follows the cycle threads into real-time scheduling, and at which level.
    The heap is frozen either way: a full garbage collection stops every thread.
    ``cycle_cpu`` (the driver, the simulated drives): once real-time is granted, every
    thread of the process goes to the CPU ``rt.cpu`` names
    (:func:`~spheroplat_ros.core.realtime.pin_process_to_cpu` says why); under normal
    scheduling a pinned process would only lose the other CPUs.
    """
    enable_stack_dump()
    freeze_start_up(node)
    priority = int(node.get_parameter('rt.priority').value)
    grant = make_process_realtime(priority, executor_priority)
    log_grant(node.get_logger(), grant, 'the executor thread')
    if cycle_cpu:
        if grant.realtime:
            pinned, line = pin_process_to_cpu(int(node.get_parameter('rt.cpu').value))
        else:
            pinned, line = True, 'CPU affinity: not pinned (normal scheduling)'
        (node.get_logger().info if pinned else node.get_logger().warning)(line)
    logging_bridge.follow_scheduling()  # it holds the interpreter lock inside rclpy

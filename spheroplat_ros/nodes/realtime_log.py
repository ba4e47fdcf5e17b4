"""One line in a node's log for what scheduling a thread got (core/realtime.py)."""

from __future__ import annotations

from typing import Any

from spheroplat_ros.core.realtime import RealtimeGrant, make_process_realtime


def log_grant(logger: Any, grant: RealtimeGrant | None, thread: str = 'a cycle thread') -> None:
    """Log ``grant``: info when granted or not asked for, a warning when refused."""
    if grant is None:
        logger.error(f'{thread} did not start')
    elif grant.refused:
        logger.warning(grant.describe())
    else:
        logger.info(grant.describe())


def claim_process_priority(node: Any, executor_priority: int) -> None:
    """In ``main()``: the executor's thread at SCHED_FIFO ``executor_priority``.

    Only when ``rt.priority`` is on. See
    :data:`spheroplat_ros.core.realtime.CONTROL_EXECUTOR_PRIORITY` for why the rest of
    the process follows the cycle threads into real-time scheduling, and at which level.
    """
    priority = int(node.get_parameter('rt.priority').value)
    log_grant(node.get_logger(), make_process_realtime(priority, executor_priority),
              'the executor thread')

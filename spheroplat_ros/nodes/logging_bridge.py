"""The core's ``logging`` records, forwarded to a node's rclpy logger (console and /rosout).

The core logs through module-level ``logging.getLogger(__name__)`` loggers under
``spheroplat_ros`` and knows nothing of ROS. A node calls :func:`install` once it exists
and :func:`remove` in ``destroy_node()``; while any node is installed, one handler on the
``spheroplat_ros`` logger hands each record to a node's logger at the matching severity
(DEBUG, INFO, WARNING, ERROR, CRITICAL as FATAL), so the core's lines reach the node's
console output and /rosout like the node's own, once:

* One handler per process, however many nodes install it, and each record goes to one
  node. A node may claim loggers (``spheroplat_ros.core.driver``: that logger and those
  below it); a record goes to the live node with the longest claim on its logger, else
  to the first installed node still alive. A node process has one node; the one-process
  demo (``spheroplat demo --bus virtual``) has all of them, and a driver fault is then
  said once, by the driver.
* The ``spheroplat_ros`` logger stops propagating while the handler is on, so a root
  handler (``logging.basicConfig``, a library's) does not print the records again, and
  Python's last-resort handler (WARNING and up on stderr when no handler is found) stays
  silent.
* Its level is the most verbose of the nodes' loggers' effective levels when they were
  installed (INFO unless ``--ros-args --log-level``), so the core does not even build
  the records that rclpy would drop.
* The thread that logs only queues the record (``logging.handlers.QueueHandler``: a put,
  no I/O); one listener thread, started by the first :func:`install`, hands the records
  to rclpy in order. A real-time node's ``main()`` then gives it the executor's
  SCHED_FIFO level (:func:`follow_scheduling`): inside rclpy it holds the interpreter
  lock, and at normal scheduling any busy process can preempt it there while the cycle
  threads wait for the lock. The core logs from its SCHED_FIFO
  cycle and receive threads, some lines under the master's lock; handed to rclpy there,
  each would wait for the console and for a /rosout publish over DDS (seen: a 4 s demo
  beside a busy loop lost the driver's heartbeat for 300 ms during start-up, and the
  drives faulted). :func:`flush` waits until every queued record is handed on.

Removing the last node hands on what is queued, stops the listener and restores the
logger's level and propagation.
"""

from __future__ import annotations

import logging
import logging.handlers
import os
import queue
import threading
import weakref
from typing import Any

#: The logger hierarchy of the package; every core module's logger is below it.
PACKAGE_LOGGER = 'spheroplat_ros'

_lock = threading.Lock()


class _NodeLogHandler(logging.Handler):
    """Hands each record to one installed node's logger."""

    def __init__(self) -> None:
        super().__init__(logging.NOTSET)
        #: (node, the logger names it claims), in the order installed.
        self.nodes: list[tuple[weakref.ref[Any], tuple[str, ...]]] = []
        #: The package logger's level and propagation before the handler went on.
        self.saved: tuple[int, bool] = (logging.NOTSET, True)
        #: The thread that runs this handler on the queued records, while installed.
        self.listener: logging.handlers.QueueListener | None = None

    def live(self) -> list[tuple[Any, tuple[str, ...]]]:
        """Return the installed nodes still alive, with their claims, in install order."""
        return [
            (node, claims)
            for node, claims in ((r(), c) for r, c in self.nodes)
            if node is not None
        ]

    def target(self, name: str = '') -> Any | None:
        """Return the logger of the node that gets logger ``name``'s records, or None."""
        best, best_length = None, -1
        for node, claims in self.live():
            length = max(
                (len(c) for c in claims if name == c or name.startswith(c + '.')), default=-1
            )
            if best is None or length > best_length:
                best, best_length = node, length
        return None if best is None else best.get_logger()

    def emit(self, record: logging.LogRecord) -> None:
        logger = self.target(record.name)
        if logger is None:  # every node gone without remove(): as if there were no handler
            if logging.lastResort is not None and record.levelno >= logging.lastResort.level:
                logging.lastResort.handle(record)
            return
        try:
            message = self.format(record)
            # One call site per severity: rclpy keys its per-caller state on the calling
            # line and refuses a severity that changes between calls of one line.
            if record.levelno >= logging.CRITICAL:
                logger.fatal(message)
            elif record.levelno >= logging.ERROR:
                logger.error(message)
            elif record.levelno >= logging.WARNING:
                logger.warning(message)
            elif record.levelno >= logging.INFO:
                logger.info(message)
            else:
                logger.debug(message)
        except Exception:
            self.handleError(record)


#: The one handler of the process, run by the listener thread.
_HANDLER = _NodeLogHandler()
#: Records on their way from the logging thread to the listener.
_QUEUE: queue.Queue[logging.LogRecord] = queue.Queue()
#: What the package logger's records go through: a put on :data:`_QUEUE`.
_ENQUEUE = logging.handlers.QueueHandler(_QUEUE)


def _sync_level(handler: _NodeLogHandler) -> None:
    # The most verbose of the nodes' levels; rclpy's severities are Python's numbers
    # (DEBUG 10 ... FATAL 50), and each node's logger drops what is below its own.
    levels = [int(node.get_logger().get_effective_level()) for node, _ in handler.live()]
    if levels:
        logging.getLogger(PACKAGE_LOGGER).setLevel(min(levels))


def install(node: Any, *claims: str) -> None:
    """Forward the core's records to ``node``'s logger: those of ``claims``, or any.

    ``claims`` are logger names (``'spheroplat_ros.core.driver'``) whose records, and
    those of the loggers below them, go to this node rather than to the first installed.
    """
    with _lock:
        package = logging.getLogger(PACKAGE_LOGGER)
        if _ENQUEUE not in package.handlers:
            _HANDLER.saved = (package.level, package.propagate)
            _HANDLER.listener = logging.handlers.QueueListener(_QUEUE, _HANDLER)
            _HANDLER.listener.start()
            package.addHandler(_ENQUEUE)
            package.propagate = False
        _HANDLER.nodes = [(r, c) for r, c in _HANDLER.nodes if r() is not None]
        _HANDLER.nodes.append((weakref.ref(node), tuple(claims)))
        _sync_level(_HANDLER)


def remove(node: Any) -> None:
    """Stop forwarding to ``node``; the last node's removal takes the handler off.

    What ``node`` logged before is handed on first (to it, while it is still alive).
    """
    flush()
    with _lock:
        _HANDLER.nodes = [(r, c) for r, c in _HANDLER.nodes if r() not in (None, node)]
        package = logging.getLogger(PACKAGE_LOGGER)
        if _HANDLER.nodes or _ENQUEUE not in package.handlers:
            _sync_level(_HANDLER)
            return
        package.removeHandler(_ENQUEUE)
        if _HANDLER.listener is not None:
            _HANDLER.listener.stop()  # hands on what is still queued, then ends its thread
            _HANDLER.listener = None
        package.setLevel(_HANDLER.saved[0])
        package.propagate = _HANDLER.saved[1]


def follow_scheduling() -> bool:
    """Give the listener thread the calling thread's scheduling policy and priority.

    For a node's ``main()`` once it is real-time (``nodes/realtime_log``). Returns
    whether the listener now has it (False: no listener, or the OS refused).
    """
    listener = _HANDLER.listener
    thread = getattr(listener, '_thread', None)  # QueueListener's, while started
    if thread is None or thread.native_id is None or not hasattr(os, 'sched_setscheduler'):
        return False
    try:
        os.sched_setscheduler(thread.native_id, os.sched_getscheduler(0), os.sched_getparam(0))
    except OSError:
        return False
    return True


def flush() -> None:
    """Wait until every record queued so far has been handed to a node's logger."""
    if _HANDLER.listener is not None:
        _QUEUE.join()


def installed_nodes() -> list[Any]:
    """Return the live nodes the handler serves, in the order they were installed."""
    with _lock:
        return [node for node, _ in _HANDLER.live()]

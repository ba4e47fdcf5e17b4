"""How a node process stops on SIGINT/SIGTERM: in its main thread, never under a callback.

**The signals.** rclpy 7.1.6's own handlers (``rclpy.init``'s default,
``SignalHandlerOptions.ALL``) shut every context down from a thread of their own, while
Python raises ``KeyboardInterrupt`` in the main thread, which then destroys the node and
its executor: the two race in C. A SIGINT 50 to 100 ms after the driver's start-up,
beside a busy loop, ended it with SIGSEGV or glibc's ``malloc_consolidate(): unaligned
fastbin chunk detected`` in 4 of 30 starts (heap corrupted; faulthandler showed the main
thread in ``destroy_node`` and the log listener crashing in pure Python); with rclpy's
handlers off, 0 of 30. :func:`init_node_process` is that one workaround: ``rclpy.init``
with ``SignalHandlerOptions.NO``, and SIGINT and SIGTERM raising ``KeyboardInterrupt`` in
the main thread, so that the stop runs in one thread from its beginning to its end (the
driver brakes first). Without rclpy's handler a signal wakes no executor; the
:func:`wake_for_signals` timer bounds how long it waits (``SIGNAL_POLL_S``). Remove both
when the wheel's handler no longer races its callers' teardown.

**Callbacks under a shutdown.** Where rclpy's signal handler is on (a process that
called plain ``rclpy.init``), it shuts the context down from the signal, whichever
callback is running then; so does any other thread that shuts a context down under a
spinning executor. A ``publish()`` after that raises ``RCLError`` ("publisher's context is
invalid"); out of a callback, that ends the spin with a traceback and a failed exit
status, although the node was only asked to stop. Seen in CI on the cueing node
(commit 7de03ca); every node that publishes from a timer or a guard condition has the
same window.

:func:`quiet_at_shutdown` wraps such a callback: the ``RCLError`` is swallowed only when
the node's context is no longer ok. With the context up it is raised as before.
"""

from __future__ import annotations

import functools
import signal
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

#: The signals that stop a node process.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: s: longest a stop signal waits for the main thread to run Python again
#: (:func:`wake_for_signals`); rclpy's own handler, which woke the executors, is off.
SIGNAL_POLL_S = 0.1


def raise_keyboard_interrupt(signum: int, _frame: Any) -> None:
    """End the main thread's spin (a Python signal handler, for SIGINT and SIGTERM alike).

    Once: a second signal (a launch's SIGTERM after its SIGINT) is ignored, so that it
    cannot cut the stop short (the driver's brake to rest); SIGKILL still ends the process.
    """
    for stop in STOP_SIGNALS:
        signal.signal(stop, signal.SIG_IGN)
    raise KeyboardInterrupt(signal.Signals(signum).name)


def raise_on_stop_signals() -> dict[int, Any]:
    """Make :data:`STOP_SIGNALS` raise ``KeyboardInterrupt`` in the main thread.

    Returns the handlers they had, for ``signal.signal`` to put back. Also for a context
    of one's own, for which rclpy installs no handler, and for a process started in the
    background of a script, which inherits SIGINT ignored.
    """
    return {signum: signal.signal(signum, raise_keyboard_interrupt) for signum in STOP_SIGNALS}


class StopFlag:
    """SIGINT and SIGTERM set a flag, raising nothing: for a loop that checks it each turn.

    A ``KeyboardInterrupt`` raised by :func:`raise_keyboard_interrupt` surfaces wherever
    the main thread next runs Python, also inside a C++ extension's call: raised while
    rclpy's ``deserialize_message`` was converting its result, it came out as pybind11's
    ``TypeError: Unable to convert function return value to a Python type`` and the
    recorder ended with a traceback and exit 1 (a loaded bench's demo failed on it). A
    loop that turns often (``spin_once`` with a timeout) takes the stop from this flag
    between two turns instead. Use it as a context manager: the handlers it replaced are
    put back on exit.
    """

    def __init__(self) -> None:
        self.signal: str | None = None  #: the name of the stop signal received, if any
        self._previous: dict[int, Any] = {}

    def __bool__(self) -> bool:
        return self.signal is not None

    def _set(self, signum: int, _frame: Any) -> None:
        if self.signal is None:  # the first one says why; later ones change nothing
            self.signal = signal.Signals(signum).name

    def __enter__(self) -> StopFlag:
        self._previous = {signum: signal.signal(signum, self._set) for signum in STOP_SIGNALS}
        return self

    def __exit__(self, *_exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def init_node_process(args: Sequence[str] | None = None) -> None:
    """``rclpy.init`` for a node process's ``main()``, without rclpy's signal handlers.

    See the module's docstring for why; call :func:`wake_for_signals` on the node.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(
        args=None if args is None else list(args), signal_handler_options=SignalHandlerOptions.NO
    )
    raise_on_stop_signals()


def wake_for_signals(node: Node) -> None:
    """Give ``node`` a timer that lets the main thread run Python every ``SIGNAL_POLL_S``.

    Python runs a signal's handler in the main thread between two bytecodes; an executor
    waiting in rcl with nothing due would otherwise hold it off.
    """
    node.create_timer(SIGNAL_POLL_S, _wake)


def _wake() -> None:
    """Nothing: the executor's return to Python is the point (:func:`wake_for_signals`)."""


def quiet_at_shutdown(callback: Callable[..., Any]) -> Callable[..., Any]:
    """Decorate a node method: an ``RCLError`` raised after shutdown ends it, returning None.

    Use it on the timer and guard-condition callbacks that publish::

        @quiet_at_shutdown
        def _on_timer(self) -> None:
            self._publisher.publish(self._next_message())
    """

    @functools.wraps(callback)
    def wrapper(node: Node, *args: Any, **kwargs: Any) -> Any:
        try:
            return callback(node, *args, **kwargs)
        except _rclpy.RCLError:
            if node.context.ok():
                raise
            return None  # SIGINT/SIGTERM shut the context down under this callback

    return wrapper


def spin_until_shutdown(node: Node, spin: Callable[[], Any] | None = None) -> None:
    """Spin ``node`` (``rclpy.spin``, or ``spin()``) until Ctrl-C or SIGTERM ends it.

    The same window as :func:`quiet_at_shutdown`, in the executor itself: when the
    signal shuts the context down between two turns of rclpy 7.1's wait loop, the next
    turn raises ``RCLError`` ("failed to initialize wait set: the given context is not
    valid") instead of ``ExternalShutdownException`` (seen: sim_drive exit 1 at the end of
    a demo). That error ends the spin quietly only when the context is down.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        if spin is None:
            rclpy.spin(node)
        else:
            spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if node.context.ok():
            raise

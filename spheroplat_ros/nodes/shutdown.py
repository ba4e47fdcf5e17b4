"""Publishing callbacks that end quietly when SIGINT/SIGTERM shuts the context down.

rclpy's signal handler shuts the context down from the signal, whichever callback is
running then. A ``publish()`` after that raises ``RCLError`` ("publisher's context is
invalid"); out of a callback, that ends the spin with a traceback and a failed exit
status, although the node was only asked to stop. Seen in CI on the cueing node
(commit 7de03ca); every node that publishes from a timer or a guard condition has the
same window.

:func:`quiet_at_shutdown` wraps such a callback: the ``RCLError`` is swallowed only when
the node's context is no longer ok. With the context up it is raised as before.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node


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

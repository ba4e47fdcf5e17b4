"""What both kinds of demo run share: spinning the demo's executor, and the operator.

The operator calls ``driver/recover`` once per fault the driver reports, at most
``demo.max_recoveries`` times, and tells the terminal what it did. Subclasses give
``executor``, ``recover_client``, ``max_recoveries`` and :meth:`faults`.
"""

from __future__ import annotations

import time
from typing import Any


class DemoOperator:
    """Spin-until and fault recovery over a subclass's executor and driver/recover client."""

    executor: Any
    recover_client: Any
    max_recoveries: int

    def __init__(self) -> None:
        self.recoveries: list[str] = []  #: the faults recovered from, one entry per call
        self._recovery: Any = None  # the driver/recover call in flight

    def faults(self) -> list[str]:
        """Return the driver's latched faults."""
        raise NotImplementedError

    def _recovered(self) -> None:
        """Take note that a driver/recover call has answered (a hook; nothing here)."""

    def spin_for(self, seconds: float, until: Any = None) -> bool:
        """Spin until ``seconds`` pass or ``until()`` is true; returns whether it was."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until is not None and until():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(until is not None and until())

    def handle_faults(self) -> str | None:
        """Call driver/recover once per fault (at most max_recoveries); return news."""
        from std_srvs.srv import Trigger

        if self._recovery is not None:
            if not self._recovery.done():
                return None
            response, self._recovery = self._recovery.result(), None
            self._recovered()
            return f'driver/recover: {response.message}'
        faults = self.faults()
        if not faults or len(self.recoveries) >= self.max_recoveries:
            return None
        self.recoveries.append('; '.join(faults))
        self._recovery = self.recover_client.call_async(Trigger.Request())
        return (
            f'driver fault: {self.recoveries[-1]}; calling driver/recover '
            f'({len(self.recoveries)} of at most {self.max_recoveries})'
        )

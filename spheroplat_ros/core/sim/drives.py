"""The simulated drives on one bus, stepped together by host tests or run by a thread.

:class:`SimulatedDrives` holds one :class:`~.drive.SimulatedDrive` per joint on a shared
bus and clock: :meth:`~SimulatedDrives.step` processes the waiting frames and advances the
drives for deterministic tests (with a :class:`ManualClock`), :meth:`~SimulatedDrives.start`
runs them on a (real-time) thread of their own, each frame handled at its arrival time.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import can

from spheroplat_ros.core.can.can_bus import ForeignDatagrams
from spheroplat_ros.core.can.frame_time import arrival_time
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS
from spheroplat_ros.core.realtime import RealtimeGrant, RealtimeThread
from spheroplat_ros.core.sim.drive import (
    DriveSnapshot,
    FaultKind,
    SimDriveConfig,
    SimulatedDrive,
)

logger = logging.getLogger(__name__)


class ManualClock:
    """A clock for tests: ``clock()`` returns the time (s) set with :meth:`advance`."""

    def __init__(self, start: float = 0.0) -> None:
        self.now = start

    def __call__(self) -> float:
        """Return the time (s)."""
        return self.now

    def advance(self, seconds: float) -> float:
        """Move time on by ``seconds`` (s); return the new time."""
        self.now += seconds
        return self.now


#: s, the shortest the drives' thread waits for a frame between two model steps.
MIN_LOOP_WAIT_S = 0.0002


class SimulatedDrives:
    """Several simulated drives on one bus, stepped together (host tests) or by a thread.

    >>> import can
    >>> bus = can.Bus(interface='virtual', channel='doc2', receive_own_messages=False)
    >>> from spheroplat_ros.core.config import load_parameters
    >>> drives = SimulatedDrives.from_parameters(bus, load_parameters(), clock=ManualClock())
    >>> {name: drive.node_id for name, drive in drives.drives.items()}
    {'yaw': 1, 'crank': 2}
    >>> drives.close(); bus.shutdown()
    """

    def __init__(
        self,
        bus: can.BusABC,
        configs: Iterable[SimDriveConfig],
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.bus = bus
        self.clock = clock
        #: The time base of the frames' timestamps (python-can: Unix time, s).
        self.wall_clock = wall_clock
        self._handled_at = -math.inf  # clock time of the last frame handled
        #: datagrams that were no CAN frame (``can_bus.is_foreign_datagram``), dropped
        self.foreign = ForeignDatagrams('simulated drives')
        self.drives: dict[str, SimulatedDrive] = {}
        for config in configs:
            if any(d.node_id == config.node_id for d in self.drives.values()):
                raise ValueError(f'two drives with node id {config.node_id}')
            self.drives[config.name] = SimulatedDrive(bus, config, clock)
        self.lock = threading.RLock()
        self._thread: RealtimeThread | None = None
        self._stop = threading.Event()

    @classmethod
    def from_parameters(
        cls,
        bus: can.BusABC,
        params: Mapping[str, Any],
        joints: Sequence[str] = ACTIVE_JOINTS,
        clock: Callable[[], float] = time.monotonic,
    ) -> SimulatedDrives:
        """Build drives for ``joints`` from flat parameters (see SimDriveConfig)."""
        return cls(bus, [SimDriveConfig.from_parameters(params, j) for j in joints], clock)

    def __getitem__(self, joint: str) -> SimulatedDrive:
        return self.drives[joint]

    def power_on(self) -> None:
        """Power all drives on (each boots after its boot delay)."""
        with self.lock:
            now = self.clock()
            for drive in self.drives.values():
                drive.power_on(now)

    def step(self, now: float | None = None) -> int:
        """Process every frame waiting on the bus, then advance all drives to ``now``.

        Returns the number of frames processed. For deterministic host tests with a
        :class:`ManualClock` and the virtual bus (whose send delivers at once).
        """
        count = 0
        with self.lock:
            now = self.clock() if now is None else now
            for drive in self.drives.values():
                drive.advance(now)
            while (msg := self.bus.recv(timeout=0.0)) is not None:
                count += 1
                for drive in self.drives.values():
                    drive.handle(msg, now)
        return count

    def inject_fault(self, joint: str, kind: FaultKind | str) -> None:
        """Inject ``kind`` into the drive of ``joint``."""
        with self.lock:
            self.drives[joint].inject_fault(kind, self.clock())

    def clear_injected_faults(self, joint: str) -> None:
        """End the lasting injected faults of ``joint``'s drive."""
        with self.lock:
            self.drives[joint].clear_injected_faults()

    def snapshot(self) -> dict[str, DriveSnapshot]:
        """Every drive's :class:`DriveSnapshot`."""
        with self.lock:
            return {name: drive.snapshot() for name, drive in self.drives.items()}

    # ------------------------------------------------------------------ real time
    def _run(self) -> None:
        max_wait = 0.05  # s: also bounds how late a stop request is seen
        while not self._stop.is_set():
            with self.lock:
                deadlines = [
                    d
                    for d in (drive.next_deadline() for drive in self.drives.values())
                    if d is not None
                ]
            # Never a zero wait: a real-time thread that cannot keep up with its model
            # must still give the CPU back between steps (recv returns on a frame anyway).
            wait = (
                max_wait
                if not deadlines
                else min(max_wait, max(MIN_LOOP_WAIT_S, min(deadlines) - self.clock()))
            )
            try:
                msg = self.bus.recv(timeout=wait)
            except can.CanError as exc:
                if self.foreign.dropped(exc):  # not a frame: the bus is fine
                    continue
                logger.error('bus receive failed: %s', exc)
                self._stop.wait(max_wait)
                continue
            if msg is None:
                with self.lock:
                    now = self.clock()
                    for drive in self.drives.values():
                        drive.advance(now)
            else:
                self.receive(msg)

    def receive(self, msg: can.Message) -> None:
        """Handle one frame from the bus at the time it arrived, not when this thread ran.

        A real drive acts on a frame when it arrives; this thread may be starved of the
        CPU (another process, the GIL) and then find several cycles' SYNCs and RPDOs
        queued. Handled all at once, their targets would jump, a following error the
        motor never had. So each frame is handled at its arrival time: its timestamp
        taken back to this clock (:func:`.frame_time.arrival_time`), never before the
        previous frame's.
        """
        with self.lock:
            now = arrival_time(msg.timestamp, self.wall_clock(), self.clock(), self._handled_at)
            self._handled_at = now
            for drive in self.drives.values():
                drive.handle(msg, now)

    def start(self, power_on: bool = True, priority: int = 0) -> RealtimeGrant | None:
        """Run the drives in a daemon thread on the real clock (``power_on`` first).

        The thread asks for SCHED_FIFO ``priority`` (0: normal scheduling), as a real
        drive's control loop has the CPU when it needs it; returns what it got.
        """
        if self._thread is not None:
            raise RuntimeError('already running')
        if power_on:
            self.power_on()
        self._stop.clear()
        self._thread = RealtimeThread(self._run, 'sim_drives', priority)
        self._thread.start()
        return self._thread.wait_granted()

    def close(self) -> None:
        """Stop the thread (if any); the bus stays the caller's to shut down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

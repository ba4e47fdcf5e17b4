"""Real-time scheduling for the threads on the control path, where the OS allows it.

Three loops carry the platform's 4 ms cycle, each on a thread of its own: the driver's
cycle (SYNC unless the kernel's BCM sends it, RPDOs, supervision, heartbeat) and its CAN
receive path, the state node's CAN receive path, and each simulated drive's control
loop. On an ordinary, shared machine a normal-priority thread can be kept off the CPU
for tens of ms by any busy process beside it; the cycle then misses its SYNC, its TPDOs
or its heartbeat and the drives quick-stop. Under ``SCHED_FIFO`` the kernel runs the
thread the moment it is ready, ahead of every normal process (docs/realtime.md).

:func:`make_current_thread_realtime` asks for it for the calling thread (Linux
schedules threads, not processes: ``sched_setscheduler(0, ...)`` changes the caller
only) and, once per process, for ``mlockall`` so that a page fault never stalls the
cycle. Either may be refused (no ``CAP_SYS_NICE``, no ``rtprio`` in limits.conf, a
container); then the thread keeps normal scheduling, and the :class:`RealtimeGrant`
says so and why, for one warning line in the node's log.

:class:`RealtimeThread` is a daemon thread that does this first thing in ``run()``, and
:class:`RealtimeLoop` a loop on one (the CAN receive loop on it is
:class:`spheroplat_ros.core.can.receive_thread.ReceiveThread`); :class:`PeriodicLoop`
calls a function at fixed deadlines on one (the cueing's setpoint output).

>>> grant = RealtimeGrant('drive-cycle', 50, 'SCHED_OTHER', 0, False,
...                       'SCHED_FIFO 50 refused: Operation not permitted')
>>> grant.describe()
'drive-cycle: normal scheduling (SCHED_FIFO 50 refused: Operation not permitted)'
>>> grant.realtime, grant.refused
(False, True)
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import gc
import logging
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Self

from spheroplat_ros.core.parameters import ParameterSpec

logger = logging.getLogger(__name__)

#: SCHED_FIFO priorities Linux accepts (sched_get_priority_min/max for SCHED_FIFO).
PRIORITY_RANGE = (1, 99)
#: ``rt.priority``, which the driver, the state node and the simulated drives declare:
#: 0 (off) or a SCHED_FIFO priority (platform.yaml: 50, the middle, as ros2_control uses).
RT_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'rt.priority',
        int,
        '',
        'SCHED_FIFO priority of the cycle threads (1..99; 0: normal scheduling); '
        'refused by the OS, they run normally with a warning',
        0,
        PRIORITY_RANGE[1],
        read_only=True,
    ),
)
#: ``rt.cpu`` values that name no CPU: the highest-numbered CPU the process may run on,
#: and none (the kernel places the threads).
CPU_LAST, CPU_ANY = -1, -2
#: ``rt.cpu``, which the processes that keep the bus's cycle declare: the driver and the
#: simulated drives (platform.yaml: -1, the last CPU; docs/realtime.md, "One CPU for the
#: cycle").
CYCLE_CPU_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'rt.cpu',
        int,
        '',
        'CPU the cycle processes (driver, simulated drives) share while they run '
        'real-time: a CPU number, -1 the highest-numbered one the process may use, '
        '-2 none (the kernel places them)',
        CPU_ANY,
        read_only=True,
    ),
)
#: SCHED_FIFO priorities of a node process's other threads (its executor's), below every
#: cycle thread and above every ordinary process. In CPython a real-time thread is only
#: as prompt as the thread holding the interpreter lock; were that an ordinary thread,
#: any busy process could preempt it mid-callback and hold the cycle thread up behind
#: the lock (seen: TPDO1 missing twice in 60 s beside one busy loop). Two levels, as FIFO
#: threads of one priority never share a CPU: the processes that keep the bus's cycle
#: and heartbeats (the driver, the drives) above the one that only watches it (the
#: state node, 0.4 CPU-seconds a second of publishing), so that a busy watcher never
#: keeps the driver's lock holder off the CPU (seen with both at 1: the driver's cycle
#: silent for 0.3 s, 2.4 s after activation, beside a busy loop).
CONTROL_EXECUTOR_PRIORITY = 2
MONITOR_EXECUTOR_PRIORITY = 1
#: How far below ``rt.priority`` the real-time threads that carry data beside the cycle
#: run: the state node's receive path and the cueing's setpoint output. Each has slack
#: (a socket buffer; the driver holds the newest setpoint for ``driver.setpoint_timeout``);
#: the cycle threads (the driver's, the drives' own) have none. At one level, a drive
#: woken by its SYNC waited for a CPU while those threads ran (SCHED_FIFO threads of one
#: priority never preempt each other), and its TPDO1 came after the next SYNC.
DATA_PATH_PRIORITY_OFFSET = 1
BACKGROUND_PRIORITY = MONITOR_EXECUTOR_PRIORITY  #: the lowest of them
#: mlockall(2) flags, <sys/mman.h>: lock what is mapped now and what is mapped later.
MCL_CURRENT, MCL_FUTURE = 1, 2
#: s, ``sys.setswitchinterval`` in a process with a real-time thread. Every Python
#: thread shares one interpreter lock; a ready real-time thread waits for it up to the
#: switch interval (5 ms by default, longer than the cycle) before the holder is asked
#: to let go. 0.5 ms keeps that wait well inside a 4 ms cycle.
REALTIME_SWITCH_INTERVAL_S = 0.0005


@dataclass(frozen=True)
class RealtimeGrant:
    """What scheduling a thread asked for and got."""

    thread: str  #: the thread's name
    requested: int  #: the SCHED_FIFO priority asked for (0: none asked)
    policy: str  #: 'SCHED_FIFO' when granted, else 'SCHED_OTHER'
    priority: int  #: the SCHED_FIFO priority (0 with SCHED_OTHER)
    memory_locked: bool  #: whether the process's memory is locked (mlockall)
    reason: str = ''  #: why real-time or the memory lock was refused ('' when both held)

    @property
    def realtime(self) -> bool:
        """Whether the thread runs under SCHED_FIFO."""
        return self.policy == 'SCHED_FIFO'

    @property
    def refused(self) -> bool:
        """Whether real-time was asked for and not granted (the node warns)."""
        return self.requested > 0 and not self.realtime

    def describe(self) -> str:
        """Return the one line a node logs about this thread."""
        if not self.realtime:
            return f'{self.thread}: normal scheduling ({self.reason})'
        memory = 'memory locked' if self.memory_locked else f'memory not locked ({self.reason})'
        return f'{self.thread}: SCHED_FIFO priority {self.priority}, {memory}'


def check_priority(priority: int) -> int:
    """Return ``priority`` if it is 0 (off) or a SCHED_FIFO priority, else raise ValueError.

    >>> check_priority(50), check_priority(0)
    (50, 0)
    >>> check_priority(100)
    Traceback (most recent call last):
    ...
    ValueError: rt.priority must be 0 (off) or 1..99, not 100
    """
    low, high = PRIORITY_RANGE
    if priority != 0 and not low <= priority <= high:
        raise ValueError(f'rt.priority must be 0 (off) or {low}..{high}, not {priority}')
    return int(priority)


@functools.cache
def _lock_memory() -> tuple[bool, str]:
    """Lock the memory once per process (cached): whether it is locked, and why not."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            return True, ''
        return False, f'mlockall: {os.strerror(ctypes.get_errno())}'
    except (OSError, AttributeError) as exc:
        return False, f'mlockall: {exc}'


def make_current_thread_realtime(priority: int) -> RealtimeGrant:
    """Ask for SCHED_FIFO ``priority`` for the calling thread (0: do not ask).

    Never raises for a refusal: the grant says what the thread has. When granted, the
    process's memory is locked (once) and its switch interval drops to
    :data:`REALTIME_SWITCH_INTERVAL_S` (if longer).
    """
    name = threading.current_thread().name
    priority = check_priority(priority)
    if priority == 0:
        return RealtimeGrant(name, 0, 'SCHED_OTHER', 0, False, 'rt.priority is 0')
    if not hasattr(os, 'sched_setscheduler'):
        return RealtimeGrant(
            name, priority, 'SCHED_OTHER', 0, False, f'no SCHED_FIFO on {sys.platform}'
        )
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return RealtimeGrant(
            name,
            priority,
            'SCHED_OTHER',
            0,
            False,
            f'SCHED_FIFO {priority} refused: {exc.strerror}; see '
            'docs/realtime.md (rtprio in limits.conf)',
        )
    if sys.getswitchinterval() > REALTIME_SWITCH_INTERVAL_S:
        sys.setswitchinterval(REALTIME_SWITCH_INTERVAL_S)
    locked, reason = _lock_memory()
    return RealtimeGrant(name, priority, 'SCHED_FIFO', priority, locked, reason)


def freeze_heap() -> int:
    """Take every object alive now out of the garbage collector's walks; return how many.

    CPython's full collection walks every tracked object with the GIL held, so every
    thread of the process stops meanwhile, the real-time ones too. In a node's process
    (rclpy, numpy, the package: ~90 000 objects) that took 25-38 ms on a 2-core machine,
    three to nine 4 ms cycles: a full collection 22 s into a demo left the driver's
    cycle 15 ms late and its receive thread with three SYNCs' TPDO1s unread, and the
    drives were quick-stopped. What is alive once a node is built (modules, classes, the
    node, its bus) lives as long as the process anyway; frozen (:func:`gc.freeze`) it is
    never walked again, and a full collection costs what was allocated since (µs).
    Call it once a process has built what it keeps, before its cycle starts.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def data_path_priority(cycle_priority: int) -> int:
    """SCHED_FIFO priority of a data-path thread beside cycle threads at ``cycle_priority``.

    Still above every executor (:data:`CONTROL_EXECUTOR_PRIORITY`); 0 (off) stays off.

    >>> data_path_priority(50), data_path_priority(0)
    (49, 0)
    """
    if not cycle_priority:
        return 0
    return max(cycle_priority - DATA_PATH_PRIORITY_OFFSET, CONTROL_EXECUTOR_PRIORITY + 1)


def make_process_realtime(
    cycle_priority: int, executor_priority: int = BACKGROUND_PRIORITY
) -> RealtimeGrant:
    """In a node's ``main()``: the calling thread at SCHED_FIFO ``executor_priority``.

    Threads it starts afterwards (the executor's) inherit the policy (POSIX threads'
    default, PTHREAD_INHERIT_SCHED). ``cycle_priority`` 0 (``rt.priority`` off) asks for
    nothing; the executor stays below the cycle threads. Only for a process of its own:
    a test's process keeps normal scheduling. Threads started before it (Fast DDS's,
    when the node was built) keep normal scheduling: raised to SCHED_FIFO too, a
    driver once did not end within 20 s of its SIGINT (1 of 3 fresh-clone suites), a
    third-party thread that waits by spinning being the likely cause (not traced).
    """
    if cycle_priority and executor_priority >= cycle_priority:
        executor_priority = max(cycle_priority - 1, 0)
    return make_current_thread_realtime(executor_priority if cycle_priority else 0)


#: Nice value of a process that only watches the cycle (the recorder). It stays under
#: normal scheduling, so it never delays a real-time thread, but the kernel's fair
#: scheduler weights it about 9 times a nice-0 process (each step is about 1.25 times):
#: beside a busy loop it gets the CPU it needs without a real-time level of its own.
#: Under SCHED_FIFO 1, it kept the drivers' lower-priority threads off the CPU and the
#: drives were quick-stopped (TPDO1 missing, in the loaded bench).
OBSERVER_NICENESS = -10


def favour_current_thread(niceness: int = OBSERVER_NICENESS) -> str:
    """Set the calling thread's nice value to ``niceness``; return the line to log.

    In Linux the nice value is per thread and threads created later inherit it: call
    it before the process starts its other threads (rclpy's, Fast DDS's, python-can's).
    Refused (no ``CAP_SYS_NICE``), the thread keeps its niceness, and the line says so.
    """
    name = threading.current_thread().name
    try:
        os.setpriority(os.PRIO_PROCESS, 0, niceness)  # 0: the calling thread (Linux)
    except (OSError, AttributeError) as exc:
        reason = getattr(exc, 'strerror', None) or str(exc)
        return f'{name}: nice {niceness} refused ({reason}); it may lose messages under load'
    return f'{name}: nice {os.getpriority(os.PRIO_PROCESS, 0)}, normal scheduling'


def pin_process_to_cpu(cpu: int) -> tuple[bool, str]:
    """Pin every thread of this process to one CPU (``rt.cpu``); return (ok, the line to log).

    Why the driver and the simulated drives share one CPU: they are one loop (the
    driver's SYNC, each drive's TPDO1 back before the next SYNC). On a virtual machine
    the host takes a vCPU away for ms at a time (steal time); with the two on different
    CPUs, a drive on a stolen vCPU stays silent while the driver's SYNCs go on, and three
    unanswered SYNCs quick-stop the platform (the loaded bench: 11 TPDO1s missed in 60
    s, all 11 in a stall of a vCPU). On one CPU a stall holds both: the drives see one
    late SYNC, as real drives, with processors of their own, see a late master (the
    same bench with both pinned so: 0 missed, through 194 stalls in one run). On a real
    platform it is the driver's CPU alone, one to isolate (docs/realtime.md). Threads
    started later inherit the mask from the thread that starts them.

    ``cpu``: a CPU number, :data:`CPU_LAST` or :data:`CPU_ANY` (nothing is pinned). A
    number may name a CPU outside the process's mask (one isolated with ``isolcpus``);
    one the kernel refuses (offline, absent, outside the cgroup's cpuset) pins nothing
    and says so (ok False).
    """
    allowed = sorted(os.sched_getaffinity(0))
    if cpu == CPU_ANY:
        return True, f'CPU affinity: not pinned (rt.cpu {CPU_ANY}), CPUs {allowed}'
    target = allowed[-1] if cpu == CPU_LAST else cpu
    for _ in range(2):  # a thread started while the first pass ran has its creator's mask
        threads = 0
        for entry in os.listdir('/proc/self/task'):
            try:
                os.sched_setaffinity(int(entry), {target})
            except ProcessLookupError:
                continue  # the thread ended meanwhile
            except OSError as exc:  # the first thread already: every one has the same limits
                return False, (
                    f'CPU affinity: pinning to CPU {target} refused ({exc.strerror}); '
                    f'not pinned, CPUs {allowed}'
                )
            threads += 1
    return True, f'CPU affinity: {threads} threads pinned to CPU {target} (rt.cpu {cpu})'


def current_policy() -> tuple[str, int]:
    """(policy name, priority) of the calling thread, as the kernel has it."""
    policy = os.sched_getscheduler(0)
    names = {os.SCHED_FIFO: 'SCHED_FIFO', os.SCHED_RR: 'SCHED_RR', os.SCHED_OTHER: 'SCHED_OTHER'}
    return names.get(policy, str(policy)), os.sched_getparam(0).sched_priority


class RealtimeThread(threading.Thread):
    """A daemon thread that asks for SCHED_FIFO before running ``target``.

    ``grant`` holds what it got once :meth:`wait_granted` returns; the owner logs it.
    """

    def __init__(self, target: Callable[[], None], name: str, priority: int) -> None:
        super().__init__(name=name, daemon=True)
        self._body = target
        self.priority = check_priority(priority)
        self.grant: RealtimeGrant | None = None
        self._granted = threading.Event()

    def run(self) -> None:
        """Ask for the scheduling, then run the body."""
        try:
            self.grant = make_current_thread_realtime(self.priority)
        finally:
            self._granted.set()
        if self.grant.refused:
            logger.debug('%s', self.grant.describe())
        self._body()

    def wait_granted(self, timeout: float = 2.0) -> RealtimeGrant | None:
        """Wait until the thread has asked; return its grant (None if it never started)."""
        self._granted.wait(timeout)
        return self.grant


class RealtimeLoop:
    """A loop (:meth:`_run`, until ``_stop`` is set) on a :class:`RealtimeThread` of its own."""

    def __init__(self, name: str, priority: int) -> None:
        self._stop = threading.Event()
        self.thread = RealtimeThread(self._run, name, priority)

    def _run(self) -> None:
        raise NotImplementedError

    def start(self) -> Self:
        """Start the loop; return self."""
        self.thread.start()
        return self

    @property
    def grant(self) -> RealtimeGrant | None:
        """What scheduling the loop's thread got (after :meth:`start`)."""
        return self.thread.wait_granted()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the loop and wait for its thread (at most ``timeout`` s)."""
        self._stop.set()
        if self.thread.is_alive() and self.thread is not threading.current_thread():
            self.thread.join(timeout)


class PeriodicLoop(RealtimeLoop):
    """Call ``body`` every ``period_s`` s, to absolute deadlines, on a real-time thread.

    Small lateness does not accumulate (the next deadline is a period after the last
    one, not after the call's end); after a call that ends past its next deadline, the
    deadlines restart at once from now, with no burst of calls to catch up: ``body``
    does what a late call owes (the cueing publishes the periods it missed on its own
    grid). An exception out of ``body`` is logged with its traceback and ends the loop
    (:attr:`error` holds it; the owner reports it): a body that failed once is not
    called again on a person's platform.
    """

    def __init__(
        self, body: Callable[[], None], period_s: float, name: str, priority: int
    ) -> None:
        if not period_s > 0.0:
            raise ValueError(f'{name}: the period must be > 0 s, not {period_s}')
        super().__init__(name, priority)
        self._body = body
        self.period_s = period_s
        self.error: BaseException | None = None  #: what ended the loop, if anything did

    def _run(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            try:
                self._body()
            except Exception as exc:  # the loop's owner reports it; the thread ends
                self.error = exc
                logger.exception('%s stopped: its body raised', self.thread.name)
                return
            deadline += self.period_s
            now = time.monotonic()
            deadline = max(deadline, now)
            self._stop.wait(deadline - now)

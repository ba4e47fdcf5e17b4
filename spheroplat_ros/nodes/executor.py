"""A multi-threaded executor that hands each ready callback to its thread pool once.

rclpy 7.1 (the Jazzy wheel, 7.1.6) has a performance bug in ``MultiThreadedExecutor``
(ros2/rclpy#1452; fixed upstream by ros2/rclpy#1547, not in this wheel). Its wait loop
yields the tasks "in progress" again before it waits, and a task handed to the thread
pool but not yet started counts as in progress. So the spin thread hands the same task
to the pool again and again, keeps every copy in a list it scans on each turn, and holds
the GIL while the pool's threads wait to start the first copy. Measured on the driver
node (tests' harness, 20 ms cycle, setpoints every 10 ms, 3 s): 5622 control-timer and
4888 setpoint hand-outs for about 150 cycles and 300 setpoints, 1361 copies pending, the
whole process stalled for up to 2 s at a time, and the driver's setpoint watchdog ramping
the platform to neutral again and again. That is a safety defect on a machine a person
sits on, not a matter of speed.

:class:`QueueOnceMultiThreadedExecutor` keeps rclpy's wait loop and changes only what
``spin_once`` does with what it yields: a task already waiting in the pool is not queued
again, and the spin thread waits (at most ``QUEUED_TASK_WAIT_S``) for the pool to run
it instead of spinning. A task leaves the "waiting" set when the pool thread returns from
it, so a coroutine callback that awaits (and so must be resumed) is queued again when it
is yielded again. ``bench/bench_executor.py`` measures both executors side by side.

A second defect of the same wheel: ``Executor.shutdown()`` from one thread while another
is inside ``spin()`` destroys the executor's guard condition under the spinning thread,
which then ends with ``AttributeError: 'NoneType' object has no attribute 'handle'``
(rclpy's ``_wait_for_ready_callbacks``, ``context_stack.enter_context(gc.handle)``;
seen in a fresh-clone run of ``bench/bench_state.py --tiny``, whose smoke test fails on
a traceback). :class:`ExecutorThread` spins an executor on a thread of its own and, on
:meth:`~ExecutorThread.stop`, ends that spin and joins the thread before the executor
shuts down.

A third: rclpy 7.1.6's ``MultiThreadedExecutor.shutdown()`` leaves its thread pool up.
Its workers are not daemons; the interpreter's exit joins them after an exit hook wakes
each registered one. A stop signal whose ``KeyboardInterrupt`` lands in the pool's
``submit`` between a worker's start and its registration leaves that worker waiting for
work forever, and the process never exits: the driver, sent SIGINT as it logged its
ready line (its first hand-out starts the first worker), hung in CI until killed, and
here in 2 of 55 such stops.
:meth:`QueueOnceMultiThreadedExecutor.shutdown` shuts the pool down too, which wakes
every worker, registered or not.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from rclpy.context import Context
from rclpy.executors import (
    ConditionReachedException,
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    ShutdownException,
    TimeoutException,
    TimeoutObject,
)
from rclpy.task import Task

QUEUED_TASK_WAIT_S = 0.01  # s: longest the spin thread waits for the pool to run a task
#: s: the longest one turn of :class:`ExecutorThread`'s spin waits; a stop waits that long.
SPIN_TURN_S = 0.05


class QueueOnceMultiThreadedExecutor(MultiThreadedExecutor):
    """``MultiThreadedExecutor`` without the repeated hand-out of queued tasks.

    Same constructor and use as rclpy's (``num_threads``, ``context``); every callback
    group keeps its meaning. Callback exceptions still propagate out of ``spin``.
    """

    def __init__(self, num_threads: int | None = None, *, context: Context | None = None) -> None:
        super().__init__(num_threads, context=context)
        self._waiting_changed = threading.Condition()
        self._waiting: set[Task] = set()  # handed to the pool, not returned from it yet

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Shut down as rclpy's does, then the pool: every worker thread ends (see above).

        Returns rclpy's answer: whether the callbacks in progress finished in time. The
        pool is joined only then; otherwise its workers end as their callbacks return.
        """
        finished = super().shutdown(timeout_sec)
        self._executor.shutdown(wait=finished)
        return finished

    def _run(self, task: Task) -> None:
        """Pool thread: run the task; once it returned, a later yield may queue it again.

        Not before: between a pool thread taking the task and the task marking itself
        executing, the spin thread would see it neither waiting nor running. While it
        runs, rclpy's wait loop does not yield it. A coroutine that returned at an
        ``await`` is pending again, and queued again when yielded again.
        """
        try:
            task()
        finally:
            with self._waiting_changed:
                self._waiting.discard(task)
                self._waiting_changed.notify_all()

    def _spin_once_impl(
        self,
        timeout_sec: float | TimeoutObject | None = None,
        wait_condition: Callable[[], bool] = lambda: False,
    ) -> None:
        try:
            task = self.wait_for_ready_callbacks(timeout_sec, None, wait_condition)[0]
        except (
            ExternalShutdownException,
            ShutdownException,
            TimeoutException,
            ConditionReachedException,
        ):
            return  # as rclpy's: spin() checks the context and the shutdown flag
        with self._waiting_changed:
            if task in self._waiting:
                # Already queued. Let the pool run it rather than spin on the GIL; the
                # bound keeps a saturated pool from holding off shutdown.
                self._waiting_changed.wait_for(
                    lambda: task not in self._waiting, QUEUED_TASK_WAIT_S
                )
                return
            self._waiting.add(task)
        self._executor.submit(self._run, task)
        if task not in self._futures:
            self._futures.append(task)
        for future in self._futures[:]:
            if future.done():
                self._futures.remove(future)
                future.result()  # a callback's exception ends the spin, as in rclpy


class ExecutorThread:
    """``executor`` spun on a daemon thread until :meth:`stop`, which shuts it down safely.

    For the benches, which spin beside their own main thread (a traceback fails their
    smoke tests). ``stop`` ends the spin
    (within :data:`SPIN_TURN_S`), joins the thread, then calls ``executor.shutdown()``:
    never while the thread is inside the executor (see the module docstring). A
    callback's exception ends the spin, as ``spin()``'s would, and is raised by ``stop``.
    """

    def __init__(self, executor: Executor, name: str = 'spin') -> None:
        self.executor = executor
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._spin, name=name, daemon=True)

    def start(self) -> ExecutorThread:
        """Start spinning; returns self."""
        self._thread.start()
        return self

    @property
    def alive(self) -> bool:
        """Whether the spin thread is still running."""
        return self._thread.is_alive()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.executor.context.ok():
                self.executor.spin_once(timeout_sec=SPIN_TURN_S)
        except BaseException as exc:
            self._error = exc

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the spin, join the thread (at most ``timeout_s``), shut the executor down."""
        self._stop.set()
        self._thread.join(timeout_s)
        self.executor.shutdown()
        if self._error is not None:
            raise self._error

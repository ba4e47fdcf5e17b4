"""QueueOnceMultiThreadedExecutor against rclpy's MultiThreadedExecutor, in-process.

The pool is made to hold a task unstarted on purpose: its only thread is busy in a
callback that waits on an event. Whatever becomes ready meanwhile must wait in the pool,
which is the state in which rclpy 7.1 hands the same task out again (ros2/rclpy#1452).
"""

import inspect
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.task import Future
from std_msgs.msg import Int32

from spheroplat_ros.nodes.executor import ExecutorThread, QueueOnceMultiThreadedExecutor

DEADLINE = 10.0  # s: a safety net against a hang, not a timing check


def wait_for(condition, what):
    end = time.monotonic() + DEADLINE
    while not condition():
        assert time.monotonic() < end, f'timed out waiting for {what}'
        time.sleep(0.005)


class BlockedPool:
    """A one-thread executor whose thread is held by a callback until ``release()``."""

    def __init__(self, context, executor_type):
        self.node = rclpy.create_node('blocked_pool', context=context)
        self.executor = executor_type(num_threads=1, context=context)
        self.executor.add_node(self.node)
        self.blocking, self.released = threading.Event(), threading.Event()
        self.ticks = 0
        # task -> times handed to the pool (the task itself as the key: an id() could be
        # reused by a later task once the first is gone)
        self.submitted: dict[object, int] = {}
        pool = self.executor._executor
        submit = pool.submit

        def counting_submit(fn, *args):
            task = args[0] if args else fn
            self.submitted[task] = self.submitted.get(task, 0) + 1
            return submit(fn, *args)

        pool.submit = counting_submit
        self.blocker = self.node.create_timer(
            0.001, self._block, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.ticker = self.node.create_timer(
            0.01, self._tick, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)

    def _block(self):
        self.blocker.cancel()
        self.blocking.set()
        self.released.wait(DEADLINE)

    def _tick(self):
        self.ticks += 1

    def start(self):
        self.thread.start()
        wait_for(self.blocking.is_set, 'the blocker to hold the pool')

    def release(self):
        self.released.set()

    def close(self):
        self.released.set()
        self.executor.shutdown()
        self.thread.join(timeout=5)
        self.node.destroy_node()


@pytest.fixture
def blocked(context):
    pools = []

    def make(executor_type):
        pools.append(BlockedPool(context, executor_type))
        return pools[-1]

    yield make
    for pool in pools:
        pool.close()


ONE_THREAD = pytest.mark.filterwarnings(
    'ignore:MultiThreadedExecutor is used with a single thread'
)


@ONE_THREAD
def test_a_task_waiting_in_the_pool_is_handed_to_it_once(blocked):
    pool = blocked(QueueOnceMultiThreadedExecutor)
    pool.start()
    time.sleep(0.3)  # the ticker is due 30 times meanwhile; its task waits behind the blocker
    assert pool.ticks == 0
    assert sorted(pool.submitted.values()) == [1, 1]  # the blocker's task, the ticker's
    pool.release()
    wait_for(lambda: pool.ticks >= 3, 'the ticker to run')
    assert max(pool.submitted.values()) == 1


@ONE_THREAD
def test_rclpy_hands_the_waiting_task_out_again(blocked):
    """The upstream bug this executor works around; when this fails, the wheel is fixed."""
    pool = blocked(MultiThreadedExecutor)
    pool.start()
    wait_for(lambda: max(pool.submitted.values()) >= 2, 'rclpy to re-submit the task')
    assert pool.ticks == 0


def test_a_coroutine_callback_is_resumed_after_its_await(context):
    """A started task that awaits is pending again: it must be queued again to finish."""
    node = rclpy.create_node('coroutine', context=context)
    executor = QueueOnceMultiThreadedExecutor(num_threads=2, context=context)
    executor.add_node(node)
    pending, steps = Future(), []

    async def awaiting():
        steps.append('started')
        steps.append(await pending)

    def completing():
        if steps == ['started'] and not pending.done():
            pending.set_result('resumed')

    executor.create_task(awaiting)
    node.create_timer(0.02, completing, callback_group=MutuallyExclusiveCallbackGroup())
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        wait_for(lambda: steps == ['started', 'resumed'], 'the coroutine to finish')
    finally:
        executor.shutdown()
        thread.join(timeout=5)
        node.destroy_node()


def test_a_callback_exception_ends_the_spin(context):
    node = rclpy.create_node('raising', context=context)
    executor = QueueOnceMultiThreadedExecutor(num_threads=2, context=context)
    executor.add_node(node)

    def boom():
        raise RuntimeError('callback failed')

    node.create_timer(0.01, boom)
    try:
        with pytest.raises(RuntimeError, match='callback failed'):
            end = time.monotonic() + DEADLINE
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        node.destroy_node()


def test_every_message_is_delivered_once_in_order(context):
    """As on rclpy's executor: a subscription in its (exclusive) group sees every message.

    (rclpy's own takes about 25 times as long over the same 200 messages here.)
    """
    node = rclpy.create_node('echo', context=context)
    received: list[int] = []
    node.create_subscription(Int32, 'ping', lambda msg: received.append(msg.data), 100)
    publisher = node.create_publisher(Int32, 'ping', 100)
    executor = QueueOnceMultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        wait_for(lambda: publisher.get_subscription_count() == 1, 'discovery')
        for k in range(200):
            publisher.publish(Int32(data=k))
            time.sleep(0.002)
        wait_for(lambda: len(received) == 200, '200 messages')
        assert received == list(range(200))
    finally:
        executor.shutdown()
        thread.join(timeout=5)
        node.destroy_node()


def test_an_executor_thread_stops_its_spin_before_the_executor_shuts_down(context):
    """ExecutorThread: callbacks run on its thread; stop joins it, then shuts down.

    rclpy 7.1.6's ``Executor.shutdown()`` under a spinning thread destroyed the guard
    condition that thread was about to wait on (AttributeError in the spin, a bench's
    traceback); after stop() the thread has ended and the executor is shut down.
    """
    node = rclpy.create_node('spun', context=context)
    ticks: list[str] = []
    node.create_timer(0.005, lambda: ticks.append(threading.current_thread().name))
    executor = QueueOnceMultiThreadedExecutor(num_threads=2, context=context)
    executor.add_node(node)
    spinner = ExecutorThread(executor, name='spun-here').start()
    try:
        wait_for(lambda: len(ticks) >= 5, 'the timer on the executor thread')
    finally:
        spinner.stop()
        node.destroy_node()
    assert not spinner.alive
    count = len(ticks)
    time.sleep(0.05)
    assert len(ticks) == count  # nothing runs any more


def test_an_executor_thread_hands_a_callback_exception_to_stop(context):
    node = rclpy.create_node('spun_raising', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def boom():
        raise RuntimeError('callback failed')

    node.create_timer(0.01, boom)
    spinner = ExecutorThread(executor).start()
    try:
        wait_for(lambda: not spinner.alive, 'the spin to end on the exception')
        with pytest.raises(RuntimeError, match='callback failed'):
            spinner.stop()
    finally:
        node.destroy_node()


def _interrupt_after_a_pool_thread_starts():
    """A tracer that raises ``KeyboardInterrupt`` where a stop signal can land in ``submit``.

    Right after ``ThreadPoolExecutor._adjust_thread_count`` started a worker and before it
    registered it (``self._threads.add(t)``, then the module's ``_threads_queues``, which
    the interpreter's exit hook wakes). A SIGINT's handler runs between two bytecodes of
    the main thread, so this is a place a real signal reaches; the tracer puts it there
    every time. Returns the tracer and the list it appends the raised interrupt to.
    """
    source, first = inspect.getsourcelines(ThreadPoolExecutor._adjust_thread_count)
    lines = [first + i for i, text in enumerate(source) if 'self._threads.add(t)' in text]
    assert len(lines) == 1, 'this Python registers a pool thread elsewhere'
    code = ThreadPoolExecutor._adjust_thread_count.__code__
    raised: list[KeyboardInterrupt] = []

    def line_tracer(frame, event, _arg):
        if event == 'line' and frame.f_lineno == lines[0] and not raised:
            raised.append(KeyboardInterrupt('SIGINT'))
            raise raised[-1]
        return line_tracer

    def tracer(frame, _event, _arg):
        return line_tracer if frame.f_code is code else None

    return tracer, raised


def _pool_threads_alive(pool) -> list[threading.Thread]:
    prefix = pool._thread_name_prefix or 'ThreadPoolExecutor-'
    return [t for t in threading.enumerate() if t.name.startswith(prefix) and t.is_alive()]


@pytest.mark.parametrize('executor_type', [QueueOnceMultiThreadedExecutor, MultiThreadedExecutor])
def test_a_stop_signal_in_the_pools_first_submit_leaves_no_thread_behind(context, executor_type):
    """After ``shutdown()`` no pool thread lives on to hold the interpreter's exit.

    Seen in CI: the driver, sent SIGINT as it logged its ready line, never exited
    (``threading._shutdown`` joining a pool thread that waited for work forever). The
    signal had landed in the executor's first ``submit``, between the worker's start and
    its registration, so the exit hook never woke it, and rclpy 7.1.6's
    ``MultiThreadedExecutor.shutdown()`` does not shut its pool down (the reference
    case: its thread is still alive).
    """
    node = rclpy.create_node('interrupted', context=context)
    node.create_timer(0.001, lambda: None)
    executor = executor_type(num_threads=2, context=context)
    executor.add_node(node)
    pool = executor._executor
    tracer, raised = _interrupt_after_a_pool_thread_starts()
    previous = sys.gettrace()
    sys.settrace(tracer)
    try:
        with pytest.raises(KeyboardInterrupt):
            executor.spin()
    finally:
        sys.settrace(previous)
    assert raised, 'the interrupt never came'
    executor.shutdown()
    node.destroy_node()
    if executor_type is QueueOnceMultiThreadedExecutor:
        wait_for(lambda: not _pool_threads_alive(pool), 'every pool thread to end')
    else:  # the wheel's defect, which ours must not have: nothing will ever wake it
        time.sleep(0.2)
        left = _pool_threads_alive(pool)
        pool.shutdown()  # so that it does not hold pytest's own exit
        assert len(left) == 1

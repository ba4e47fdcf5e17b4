"""Real-time scheduling of the cycle threads: what is asked, what the kernel says it got."""

import json
import os
import subprocess
import sys
import threading

import pytest

from spheroplat_ros.core.realtime import (
    BACKGROUND_PRIORITY,
    CPU_ANY,
    CPU_LAST,
    PeriodicLoop,
    RealtimeThread,
    check_priority,
    current_policy,
    favour_current_thread,
    freeze_heap,
)


def _policy_in(priority: int) -> tuple:
    """Run a RealtimeThread at ``priority``; return its grant and the kernel's view in it."""
    seen = {}
    thread = RealtimeThread(lambda: seen.update(policy=current_policy()), 'rt-test', priority)
    thread.start()
    thread.join(5.0)
    return thread.grant, seen['policy']


def test_a_granted_thread_runs_under_sched_fifo_at_its_priority_and_a_refused_one_says_why():
    grant, (policy, priority) = _policy_in(50)
    # The grant is what the kernel has, granted or not (CI runs as root: granted).
    if grant.realtime:
        assert (policy, priority) == ('SCHED_FIFO', 50)
        assert grant.describe().startswith('rt-test: SCHED_FIFO priority 50, memory ')
    else:
        assert grant.refused and 'refused' in grant.reason
        assert policy == 'SCHED_OTHER'
    assert threading.current_thread().name == 'MainThread'
    assert current_policy()[0] == 'SCHED_OTHER'  # only the thread itself changed


def test_priority_zero_asks_for_nothing():
    grant, (policy, priority) = _policy_in(0)
    assert (policy, priority) == ('SCHED_OTHER', 0)
    assert not grant.realtime and not grant.refused
    assert grant.describe() == 'rt-test: normal scheduling (rt.priority is 0)'


def test_threads_started_by_a_real_time_thread_inherit_its_policy():
    # What make_process_realtime relies on: the executor's threads, started after main()
    # took SCHED_FIFO 1, run at FIFO 1 too.
    seen = {}

    def spawn() -> None:
        child = threading.Thread(target=lambda: seen.update(child=current_policy()))
        child.start()
        child.join()

    parent = RealtimeThread(spawn, 'parent', BACKGROUND_PRIORITY)
    parent.start()
    parent.join(5.0)
    expected = ('SCHED_FIFO', BACKGROUND_PRIORITY) if parent.grant.realtime else ('SCHED_OTHER', 0)
    assert seen['child'] == expected


@pytest.mark.parametrize('priority', [-1, 100, 1000])
def test_a_priority_outside_fifo_range_is_refused_before_any_thread_starts(priority):
    with pytest.raises(ValueError, match=r'rt\.priority must be 0'):
        check_priority(priority)
    with pytest.raises(ValueError):
        RealtimeThread(lambda: None, 'never', priority)


class _Cycle:
    """An object in a reference cycle: only the garbage collector frees it."""

    def __init__(self) -> None:
        self.me = self


def test_freezing_the_heap_collects_garbage_first_then_keeps_live_objects_out_of_full_walks():
    import gc
    import weakref

    kept = [{'i': i} for i in range(20_000)]  # a start-up's worth of live objects
    garbage = weakref.ref(_Cycle())
    try:
        frozen = freeze_heap()
        assert garbage() is None  # the garbage went before the freeze, not into it
        assert frozen == gc.get_freeze_count() >= len(kept)
        assert len(gc.get_objects()) < len(kept)  # a full collection no longer walks them
        later = weakref.ref(_Cycle())
        gc.collect()
        assert later() is None  # the collector still frees what comes after
    finally:
        gc.unfreeze()
    assert kept[-1] == {'i': 19_999}


def test_a_periodic_loop_calls_its_body_until_stopped_and_a_raising_body_ends_it():
    calls = threading.Semaphore(0)
    loop = PeriodicLoop(calls.release, 0.001, 'periodic-test', 0).start()
    try:
        for _ in range(5):  # called again and again, not once
            assert calls.acquire(timeout=10.0)
    finally:
        loop.stop()
    assert not loop.thread.is_alive() and loop.error is None

    failures: list[int] = []

    def fail() -> None:
        failures.append(1)
        raise ZeroDivisionError('cueing core')

    broken = PeriodicLoop(fail, 0.001, 'periodic-broken', 0).start()
    broken.thread.join(10.0)
    assert not broken.thread.is_alive()  # ended by its body, not by a stop
    assert isinstance(broken.error, ZeroDivisionError) and failures == [1]  # never again


@pytest.mark.parametrize('period', [0.0, -0.004, float('nan')])
def test_a_periodic_loop_refuses_a_period_that_is_not_positive(period):
    with pytest.raises(ValueError, match='period must be > 0'):
        PeriodicLoop(lambda: None, period, 'periodic-bad', 0)


def test_an_observer_thread_is_favoured_by_the_fair_scheduler_and_says_so():
    seen = {}

    def favoured() -> None:
        seen['line'] = favour_current_thread(-5)
        seen['nice'] = os.getpriority(os.PRIO_PROCESS, 0)  # this thread's, in Linux

    thread = threading.Thread(target=favoured, name='observer-test')
    thread.start()
    thread.join(10.0)
    assert seen['nice'] == -5
    assert seen['line'] == 'observer-test: nice -5, normal scheduling'
    assert os.getpriority(os.PRIO_PROCESS, 0) == 0  # the test's own thread is untouched


#: Run in a process of its own (pinning is per process): the mask it inherited, threads
#: started before and after ``pin_process_to_cpu``, then every thread's mask, each as
#: the kernel lists it.
_PIN_SCRIPT = """
import json, os, sys, threading
from spheroplat_ros.core.realtime import pin_process_to_cpu
def cpu_list(status):
    return [l.split(':')[1].strip() for l in open(status).read().splitlines()
            if l.startswith('Cpus_allowed_list')][0]
inherited = cpu_list('/proc/self/status')
release = threading.Event()
before = [threading.Thread(target=release.wait) for _ in range(3)]
for t in before: t.start()
ok, line = pin_process_to_cpu(int(sys.argv[1]))
after = threading.Thread(target=release.wait); after.start()
masks = {tid: cpu_list(f'/proc/self/task/{tid}/status') for tid in os.listdir('/proc/self/task')}
release.set()
print(json.dumps({'ok': ok, 'line': line, 'inherited': inherited, 'masks': masks}))
"""


def _pin_in_a_process(cpu: int) -> dict:
    done = subprocess.run(
        [sys.executable, '-c', _PIN_SCRIPT, str(cpu)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return json.loads(done.stdout)


def test_pinning_puts_every_thread_before_and_after_it_on_the_last_cpu():
    last = max(os.sched_getaffinity(0))
    seen = _pin_in_a_process(CPU_LAST)
    assert seen['ok'], seen['line']
    assert len(seen['masks']) == 5  # main, 3 before, 1 after
    assert set(seen['masks'].values()) == {str(last)}, seen['masks']
    assert seen['line'] == f'CPU affinity: 4 threads pinned to CPU {last} (rt.cpu -1)'


def test_a_cpu_the_kernel_refuses_or_none_pins_nothing_and_says_so():
    absent = os.cpu_count() + 1  # no such CPU
    refused = _pin_in_a_process(absent)
    assert not refused['ok']
    assert refused['line'].startswith(f'CPU affinity: pinning to CPU {absent} refused (')
    assert set(refused['masks'].values()) == {refused['inherited']}
    unpinned = _pin_in_a_process(CPU_ANY)
    assert unpinned['ok'] and unpinned['line'].startswith('CPU affinity: not pinned (rt.cpu -2)')
    assert set(unpinned['masks'].values()) == {unpinned['inherited']}

"""Real-time scheduling of the cycle threads: what is asked, what the kernel says it got."""

import os
import socket
import threading
import time

import can
import pytest

from spheroplat_ros.cli.demo import free_udp_port
from spheroplat_ros.core.can.can_bus import is_foreign_datagram, open_bus
from spheroplat_ros.core.realtime import (
    BACKGROUND_PRIORITY,
    RealtimeThread,
    ReceiveThread,
    check_priority,
    current_policy,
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


def test_the_receive_thread_hands_every_frame_over_in_order_and_stops():
    channel = f'rt-receive-{os.getpid()}'
    with (
        can.Bus(interface='virtual', channel=channel) as bus,
        can.Bus(interface='virtual', channel=channel) as sender,
    ):
        frames, errors, done = [], [], threading.Event()

        def on_frame(msg: can.Message) -> None:
            frames.append(msg.arbitration_id)
            if len(frames) == 100:
                done.set()

        receiver = ReceiveThread(bus, on_frame, errors.append, 'rx-test', 0).start()
        for i in range(100):
            sender.send(can.Message(arbitration_id=0x100 + i, is_extended_id=False))
        assert done.wait(5.0)
        receiver.stop()
        assert not receiver.thread.is_alive()
    assert frames == [0x100 + i for i in range(100)] and errors == []


def test_a_receive_error_is_reported_and_the_thread_reads_on():
    channel = f'rt-error-{os.getpid()}'
    with (
        can.Bus(interface='virtual', channel=channel) as bus,
        can.Bus(interface='virtual', channel=channel) as sender,
    ):
        recv, failures = bus.recv, iter([can.CanOperationError('bus down')])

        def flaky_recv(timeout=None):
            failure = next(failures, None)
            if failure is not None:
                raise failure
            return recv(timeout)

        bus.recv = flaky_recv
        frames, errors = [], []
        receiver = ReceiveThread(
            bus, frames.append, errors.append, 'rx-err', 0, error_backoff_s=0.001
        ).start()
        sender.send(can.Message(arbitration_id=0x181, is_extended_id=False))
        for _ in range(500):
            if frames:
                break
            threading.Event().wait(0.01)
        receiver.stop()
    assert [str(e) for e in errors] == ['bus down'] and len(frames) == 1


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


def test_a_datagram_that_is_no_frame_is_dropped_and_the_bus_read_on():
    # On python-can's udp_multicast bus, another program's datagram on the port (seen: a
    # DDS participant's discovery announcements) is no frame: the reader drops it and
    # reads on at once, and never takes it for the bus failing (which latches BUS_DOWN
    # in the driver, and held the simulated drives back 50 ms: three SYNCs unanswered).
    port = free_udp_port()
    bus = open_bus('udp_multicast', f'239.74.163.9:{port}')
    sender = open_bus('udp_multicast', f'239.74.163.9:{port}')
    frames, errors = [], []
    reader = ReceiveThread(bus, frames.append, errors.append, 'foreign-test', 0, poll_s=0.01)
    reader.start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as foreign:
            # To the group: every socket on it gets it (a unicast one only one of them).
            foreign.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            foreign.sendto(b'RTPS\x02\x03\x01\x0f not a frame', ('239.74.163.9', port))
        deadline = time.monotonic() + 10.0
        while reader.foreign.count == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        sender.send(can.Message(arbitration_id=0x080, data=b'', is_extended_id=False))
        while not frames and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        reader.stop()
        bus.shutdown()
        sender.shutdown()
    assert reader.foreign.count == 1
    assert errors == []
    assert [f.arbitration_id for f in frames] == [0x080]
    assert is_foreign_datagram(can.CanOperationError('x')) is False  # no cause: the bus

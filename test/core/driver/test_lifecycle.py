"""The driver's lifecycle sequences in the core (core/driver/lifecycle.py: activate,
deactivate, stop_gracefully, shut_down, restart_drives), against the simulated drives.

Deterministic where the sequence allows it (master_harness: a manual clock, the cycles
stepped by the harness while the sequence blocks); the stop on a cycle thread of its own
runs the real threads on the real clock.
"""

import threading
import time
from dataclasses import replace
from itertools import pairwise

import can
import pytest
from master_harness import Harness, platform_params, relaxed_params

from spheroplat_ros.core.can.cia402 import Cia402State
from spheroplat_ros.core.can.pdo import decode_rpdo1, decode_tpdo1, encode_nmt
from spheroplat_ros.core.driver.config import MasterConfig
from spheroplat_ros.core.driver.drive_master import CycleRunner, DriveMaster
from spheroplat_ros.core.driver.lifecycle import activate, deactivate, restart_drives, shut_down
from spheroplat_ros.core.driver.setpoints import parse_setpoint
from spheroplat_ros.core.driver.status import MasterError, MasterPhase
from spheroplat_ros.core.driver.supervision import FaultCause
from spheroplat_ros.core.sim.drives import SimulatedDrives

YAW, CRANK = 1, 2
NODES = (('yaw', YAW), ('crank', CRANK))
ENABLE_OPERATION, QUICK_STOP, DISABLE_VOLTAGE = 0x0F, 0x02, 0x00
MASTER_FRAMES = {0x000, 0x080, 0x200 + YAW, 0x200 + CRANK, 0x700 + 127}


@pytest.fixture
def harness():
    h = Harness()
    yield h
    h.close()


@pytest.fixture
def moving(harness):
    """Both drives enabled and both joints at speed towards a far setpoint."""
    h = harness
    h.start_up()
    h.enable()
    for _ in range(60):  # 0.24 s: both still accelerating or at full speed
        h.master.set_setpoint(parse_setpoint(['yaw', 'crank'], [1.5, 0.3], [], h.clock()))
        h.step()
    for joint, _node in NODES:
        assert abs(h.drives[joint].snapshot().velocity_counts) > 1000.0, joint
    return h


class StubRunner:
    """Stands for the cycle thread (the harness runs the cycles); records when it stops."""

    def __init__(self, h):
        self.h = h
        self.stopped_with = None

    def stop(self):
        assert self.stopped_with is None, 'stopped twice'
        self.stopped_with = (
            self.h.master.phase,
            self.h.master.cycling,
            tuple(self.h.drives[j].state for j, _ in NODES),
        )


def held_where_measured(h, node, start):
    """(target, the position of the TPDO1 the master had read) of each RPDO1 that is not
    'enable operation', in the order sent."""
    pairs, measured = [], None
    for msg in h.frames[start:]:
        if msg.arbitration_id == 0x180 + node:
            measured = decode_tpdo1(msg.data).position_counts
        elif msg.arbitration_id == 0x200 + node:
            rpdo = decode_rpdo1(msg.data)
            if rpdo.controlword != ENABLE_OPERATION:
                pairs.append((rpdo.target_counts, measured))
    return pairs


def assert_braked_then_disabled(h, start):
    """Targets without a step, braked to rest before the first disabling controlword,
    then held where the drives stand, both drives switch on disabled."""
    for joint, node in NODES:
        rpdos = h.rpdos(node, start)
        words = [cw for cw, _ in rpdos]
        targets = [t for _, t in rpdos]
        cfg = h.config.drive(joint)
        per_rad = cfg.scaling.counts_per_rad
        steps = [b - a for a, b in pairwise(targets)]
        assert max(map(abs, steps)) <= cfg.limits.max_velocity * h.dt * per_rad + 1, joint
        assert (
            max(abs(b - a) for a, b in pairwise(steps))
            <= cfg.limits.max_acceleration * h.dt**2 * per_rad + 2
        ), joint  # braked, no step
        first_off = next(i for i, w in enumerate(words) if w != ENABLE_OPERATION)
        assert first_off > 10, joint  # it braked first, for a while ...
        directions = {(b > a) - (b < a) for a, b in pairwise(targets[:first_off])}
        assert len(directions - {0}) == 1, joint  # ... without turning back
        assert targets[first_off - 2] == targets[first_off - 1], joint  # at rest, then off
        assert set(words[first_off:]) <= {0x07, 0x06, DISABLE_VOLTAGE}, (joint, words)
        assert words[-1] == DISABLE_VOLTAGE, joint
        held = held_where_measured(h, node, start)
        assert held and all(target == measured for target, measured in held), (joint, held)
        assert h.drives[joint].state is Cia402State.SWITCH_ON_DISABLED, joint
        assert h.drives[joint].snapshot().velocity_counts == 0.0, joint


def stopping(h):
    """Whether the sequence has asked for the stop (no cycle needed for that)."""
    return lambda: h.master.phase is not MasterPhase.ENABLED


def master_frames_since(h, start):
    return [m for m in h.frames[start:] if m.arbitration_id in MASTER_FRAMES]


# ---------------------------------------------------------------------------- activate
def test_activate_starts_the_cycle_and_enables_both_drives(harness):
    h = harness
    h.start_up()
    start = len(h.frames)
    h.blocking(activate, h.master)
    assert h.master.phase is MasterPhase.ENABLED and h.master.cycling
    for joint, node in NODES:
        assert h.drives[joint].state is Cia402State.OPERATION_ENABLED
        words = [cw for cw, _ in h.rpdos(node, start)]
        assert [w for i, w in enumerate(words) if i == 0 or w != words[i - 1]] == [
            0x06,
            0x07,
            ENABLE_OPERATION,
        ]
    assert h.master.faults == ()


def test_a_failed_activate_quick_stops_both_then_stops_the_cycle():
    h = Harness(platform_params(sim__yaw__initial_position=3.3))  # yaw outside its range
    try:
        h.start_up()
        start = len(h.frames)
        with pytest.raises(MasterError, match='position out of range'):
            h.blocking(activate, h.master)
        causes = [f.cause for f in h.master.faults]
        assert causes == [FaultCause.POSITION_OUT_OF_RANGE, FaultCause.HALT_REQUESTED]
        assert not h.master.cycling
        for joint, node in NODES:
            words = [cw for cw, _ in h.rpdos(node, start)]
            assert QUICK_STOP in words, joint  # the quick stop went out before the stop
            assert words[-1] == QUICK_STOP, joint
            assert ENABLE_OPERATION not in words, joint
            assert h.drives[joint].state is not Cia402State.OPERATION_ENABLED, joint
        start = len(h.frames)
        h.step(20)
        assert h.rpdos(YAW, start) == [] and h.rpdos(CRANK, start) == []  # cycle stopped
    finally:
        h.close()


def test_an_activate_that_times_out_sends_the_quick_stop_before_stopping_the_cycle():
    # No fault before the halt: only the wait after it lets the cycle send the quick stop.
    # A 20 ms cycle: the wait (5 tick periods) is 100 ms of real time for the harness's
    # thread to run a cycle in, even on a loaded host.
    h = Harness(cycle_period=0.02)
    try:
        h.start_up()
        start = len(h.frames)
        with pytest.raises(MasterError, match=r'cannot enable the drives within 0\.0 s'):
            h.blocking(activate, h.master, 0.0)
        assert [f.cause for f in h.master.faults] == [FaultCause.HALT_REQUESTED]
        assert not h.master.cycling
        for joint, node in NODES:
            words = [cw for cw, _ in h.rpdos(node, start)]
            assert words and words[-1] == QUICK_STOP, (joint, words)
    finally:
        h.close()


# ---------------------------------------------------------------------------- deactivate
def test_deactivate_brakes_to_rest_disables_then_stops_the_cycle(moving):
    h = moving
    start = len(h.frames)
    h.blocking(deactivate, h.master, once=stopping(h))
    assert h.master.phase is MasterPhase.CONFIGURED and not h.master.cycling
    assert h.master.faults == ()
    assert_braked_then_disabled(h, start)
    start = len(h.frames)
    h.step(100)
    # No more SYNC or RPDO; the heartbeat goes on (the drives' consumer stays quiet).
    assert {m.arbitration_id for m in master_frames_since(h, start)} == {0x700 + 127}


def moving_at(cycle_period: float) -> Harness:
    """As the ``moving`` fixture, at ``cycle_period``: both joints at speed."""
    h = Harness(cycle_period=cycle_period)
    h.start_up()
    h.enable()
    for _ in range(15):
        h.master.set_setpoint(parse_setpoint(['yaw', 'crank'], [1.5, 0.3], [], h.clock()))
        h.step()
    return h


def test_a_failed_deactivate_sends_the_quick_stop_before_it_stops_the_cycle():
    # A 20 ms cycle: the wait after the halt (5 tick periods) is 100 ms of real time for
    # the harness's thread to run a cycle in, even on a loaded host (as for activate).
    h = moving_at(0.02)
    try:
        start = len(h.frames)
        with pytest.raises(MasterError, match=r'cannot disable the drives within 0\.0 s'):
            h.blocking(deactivate, h.master, 0.0)  # no time to brake: it must fail
        assert [f.cause for f in h.master.faults] == [FaultCause.HALT_REQUESTED]
        assert not h.master.cycling
        # quick stop latched: on its way to (or at) switch on disabled, never enabled again
        assert h.master.phase in (MasterPhase.DISABLING, MasterPhase.CONFIGURED)
        assert_quick_stop_sent(h, start)
    finally:
        h.close()


def assert_quick_stop_sent(h: Harness, start: int) -> None:
    """Each drive got the quick stop after ``start``, and no enabling command after it."""
    for joint, node in NODES:
        words = [cw for cw, _ in h.rpdos(node, start)]
        assert QUICK_STOP in words, (joint, words)
        after = words[words.index(QUICK_STOP) :]
        assert set(after) <= {QUICK_STOP, DISABLE_VOLTAGE}, (joint, after)


def test_a_shut_down_after_an_error_sends_the_quick_stop_before_it_stops_the_threads():
    h = moving_at(0.02)
    try:
        runner = StubRunner(h)
        start = len(h.frames)
        h.blocking(shut_down, h.master, runner, False, True)
        assert [f.cause for f in h.master.faults] == [FaultCause.HALT_REQUESTED]
        assert h.master.phase is MasterPhase.CLOSED and not h.master.cycling
        assert_quick_stop_sent(h, start)
    finally:
        h.close()


# ---------------------------------------------------------------------------- shut down
def test_graceful_shut_down_brakes_disables_then_stops_the_threads(moving):
    h = moving
    runner = StubRunner(h)
    start = len(h.frames)
    h.blocking(shut_down, h.master, runner, True, once=stopping(h))
    # The cycle thread is stopped only once both drives are disabled.
    assert runner.stopped_with == (
        MasterPhase.CONFIGURED,
        True,
        (Cia402State.SWITCH_ON_DISABLED,) * 2,
    )
    assert h.master.phase is MasterPhase.CLOSED and not h.master.cycling
    assert h.master.faults == ()
    assert_braked_then_disabled(h, start)
    start = len(h.frames)
    h.step(100)
    assert master_frames_since(h, start) == []  # closed: not even a heartbeat


def test_shut_down_without_graceful_stops_at_once(moving):
    h = moving
    runner = StubRunner(h)
    start = len(h.frames)
    shut_down(h.master, runner)
    assert runner.stopped_with[:2] == (MasterPhase.ENABLED, True)  # nothing braked
    assert h.master.phase is MasterPhase.CLOSED and not h.master.cycling
    h.step(10)
    assert master_frames_since(h, start) == []


def test_shut_down_of_a_master_that_does_not_cycle_only_closes(harness):
    h = harness
    h.start_up()
    runner = StubRunner(h)
    start = len(h.frames)
    shut_down(h.master, runner, graceful=True)
    assert runner.stopped_with[:2] == (MasterPhase.CONFIGURED, False)
    assert h.master.phase is MasterPhase.CLOSED
    h.step(10)
    assert master_frames_since(h, start) == []


def test_a_failed_graceful_stop_quick_stops_and_still_closes(moving):
    h = moving
    h.master.config = replace(h.master.config, startup_timeout=1e-6)  # no time to disable
    runner = StubRunner(h)
    start = len(h.frames)
    with pytest.raises(MasterError, match='cannot disable the drives'):
        h.blocking(shut_down, h.master, runner, True)
    assert runner.stopped_with is not None and h.master.phase is MasterPhase.CLOSED
    assert FaultCause.HALT_REQUESTED in [f.cause for f in h.master.faults]
    for _joint, node in NODES:  # the quick stop went out while the cycle still ran
        assert QUICK_STOP in [cw for cw, _ in h.rpdos(node, start)]


def test_a_graceful_stop_without_a_cycle_thread_runs_one_of_its_own():
    """The executor and the cycle thread gone, the drives enabled: the stop still gets
    its cycles, and leaves no thread behind."""
    params = relaxed_params()
    channel = f'sequences-{time.monotonic_ns()}'
    sim_bus = can.Bus(interface='virtual', channel=channel)
    master_bus = can.Bus(interface='virtual', channel=channel)
    config = replace(MasterConfig.from_parameters(params), use_bcm_sync=False)
    drives = SimulatedDrives.from_parameters(sim_bus, params)
    master = DriveMaster(master_bus, config)
    runner = CycleRunner(master, period=config.cycle_period)
    try:
        drives.start(priority=config.realtime_priority)
        master.open()
        runner.start()
        master.start_up()
        activate(master, timeout=3.0)
        runner.stop()  # the cycle thread gone; the master still cycling
        assert master.cycling
        shut_down(master, None, graceful=True)
        assert master.phase is MasterPhase.CLOSED
        for joint, _node in NODES:
            assert drives[joint].state is Cia402State.SWITCH_ON_DISABLED, joint
        assert not [t for t in threading.enumerate() if t.name == 'drive-cycle']
    finally:
        runner.stop()
        master.close()
        drives.close()
        sim_bus.shutdown()
        master_bus.shutdown()


# ---------------------------------------------------------------------------- init
def test_restart_drives_of_an_inactive_driver_starts_up_again_without_enabling(harness):
    h = harness
    h.start_up()
    start = len(h.frames)
    assert h.blocking(restart_drives, h.master, cycles=False) is False
    assert h.master.phase is MasterPhase.CONFIGURED and not h.master.cycling
    nmt = [bytes(m.data) for m in h.frames[start:] if m.arbitration_id == 0]
    assert nmt == [
        encode_nmt(0x82, YAW),
        encode_nmt(0x82, CRANK),
        encode_nmt(0x01, YAW),
        encode_nmt(0x01, CRANK),
    ]


def test_restart_drives_of_a_cycling_driver_enables_again(harness):
    h = harness
    h.start_up()
    h.master.start_cycle()  # active, the drives not enabled (a failed enable, recovered)
    h.step(5)
    start = len(h.frames)
    assert h.blocking(restart_drives, h.master) is True
    assert h.master.phase is MasterPhase.ENABLED and h.master.cycling
    assert [bytes(m.data) for m in h.frames[start:] if m.arbitration_id == 0][:2] == [
        encode_nmt(0x82, YAW),
        encode_nmt(0x82, CRANK),
    ]
    for joint, _node in NODES:
        assert h.drives[joint].state is Cia402State.OPERATION_ENABLED

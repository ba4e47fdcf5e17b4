"""DriveMaster against the simulated CiA 402 drives on python-can's virtual bus.

Most tests are deterministic (master_harness: a manual clock, the drives stepped and the
master's bus polled in a fixed order); a few run the real threads (the receive Notifier,
CycleRunner, the drives' own thread, the periodic SYNC task) on the real clock.
"""

import math
import time
from contextlib import contextmanager
from dataclasses import replace
from itertools import pairwise

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from master_harness import Harness, platform_params, relaxed_params

from spheroplat_ros.core.can.canopen_ids import SYNC_COB_ID, NmtState
from spheroplat_ros.core.can.cia402 import Cia402State, ObjectIndex
from spheroplat_ros.core.can.pdo import encode_nmt
from spheroplat_ros.core.driver.config import MasterConfig
from spheroplat_ros.core.driver.drive_master import LATE_FRACTION, CycleRunner, DriveMaster
from spheroplat_ros.core.driver.sdo_configuration import interpolation_period
from spheroplat_ros.core.driver.setpoints import SetpointError, parse_setpoint
from spheroplat_ros.core.driver.status import MasterError, MasterPhase
from spheroplat_ros.core.driver.supervision import (
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_TX_PASSIVE,
    FaultCause,
)
from spheroplat_ros.core.sim.drive import FaultKind
from spheroplat_ros.core.sim.drives import ManualClock, SimulatedDrives

QUICK_STOP = 0x02
YAW, CRANK = 1, 2


@pytest.fixture
def harness():
    h = Harness()
    yield h
    h.close()


@pytest.fixture
def enabled(harness):
    harness.start_up()
    harness.enable()
    return harness


def setpoint(h, yaw, crank, yaw_velocity=0.0, crank_velocity=0.0):
    h.master.set_setpoint(
        parse_setpoint(['yaw', 'crank'], [yaw, crank], [yaw_velocity, crank_velocity], h.clock())
    )


def sim_state(h, joint):
    return h.drives[joint].state


def fault_causes(h):
    return [(f.cause, f.drive) for f in h.master.faults]


# ---------------------------------------------------------------------------- start-up
def test_start_up_configures_the_drives_over_sdo(harness):
    harness.start_up()
    assert harness.master.phase is MasterPhase.CONFIGURED
    for joint, drive_config in (
        ('yaw', harness.config.drive('yaw')),
        ('crank', harness.config.drive('crank')),
    ):
        sim = harness.drives[joint]
        assert sim.nmt_state is NmtState.OPERATIONAL
        assert sim.value(ObjectIndex.MODES_OF_OPERATION) == 8
        assert (
            sim.value(ObjectIndex.INTERPOLATION_TIME_PERIOD, 1),
            sim.value(ObjectIndex.INTERPOLATION_TIME_PERIOD, 2),
        ) == (4, -3)
        assert sim.value(ObjectIndex.PRODUCER_HEARTBEAT_TIME) == 100
        assert sim.value(ObjectIndex.CONSUMER_HEARTBEAT_TIME, 1) == (127 << 16) | 300
        low, high = drive_config.counts_range
        assert (
            sim.value(ObjectIndex.SOFTWARE_POSITION_LIMIT, 1),
            sim.value(ObjectIndex.SOFTWARE_POSITION_LIMIT, 2),
        ) == (low, high)
        assert (
            sim.value(ObjectIndex.FOLLOWING_ERROR_WINDOW)
            == drive_config.following_error_window_counts
        )
        assert sim.value(ObjectIndex.QUICK_STOP_OPTION_CODE) == 6
    # NMT reset communication (0x82) before, NMT start (0x01) after the configuration
    nmt = [bytes(m.data) for m in harness.frames if m.arbitration_id == 0]
    assert nmt == [
        encode_nmt(0x82, YAW),
        encode_nmt(0x82, CRANK),
        encode_nmt(0x01, YAW),
        encode_nmt(0x01, CRANK),
    ]


def test_enable_walks_the_power_state_machine(harness):
    harness.start_up()
    start = len(harness.frames)
    harness.enable()
    for joint, node in (('yaw', YAW), ('crank', CRANK)):
        assert sim_state(harness, joint) is Cia402State.OPERATION_ENABLED
        words = [cw for cw, _ in harness.rpdos(node, start)]
        steps = [w for i, w in enumerate(words) if i == 0 or w != words[i - 1]]
        assert steps == [0x06, 0x07, 0x0F]  # shutdown, switch on, enable operation
        assert harness.drives[joint].transitions[-3:] == [2, 3, 4]
        assert {t for _, t in harness.rpdos(node, start)} == {0}  # enabled where it stands


def test_start_up_fails_clearly_without_drives():
    params = platform_params(driver__startup_timeout=0.3)
    h = Harness(params, startup_timeout=0.3)
    h.drives.close()
    h.drives = SimulatedDrives(h.sim_bus, [], h.clock)
    try:
        with pytest.raises(MasterError, match=r'yaw \(node 1\): no boot-up'):
            h.start_up()
    finally:
        h.close()


# ---------------------------------------------------------------------------- motion
@pytest.mark.parametrize('cycle', [0.004, 0.001], ids=['250Hz', '1kHz'])
def test_follows_a_setpoint_stream(cycle):
    h = Harness(platform_params(can__cycle_period=cycle))
    try:
        h.start_up()
        h.enable()
        period_ms = h.drives['yaw'].value(ObjectIndex.INTERPOLATION_TIME_PERIOD, 1)
        assert period_ms == round(cycle * 1e3)
        follow_a_sine(h, cycles=round(2.0 / cycle))
    finally:
        h.close()


def follow_a_sine(h, cycles):
    worst = 0.0
    for k in range(cycles):
        t = k * h.dt
        setpoint(
            h,
            0.3 * math.sin(2 * t),
            0.1 * math.sin(3 * t),
            0.6 * math.cos(2 * t),
            0.3 * math.cos(3 * t),
        )
        h.step()
        if k * h.dt > 0.8:  # past the limiter's catching up from rest
            status = h.master.status()
            for drive, want in zip(
                status.drives, (0.3 * math.sin(2 * t), 0.1 * math.sin(3 * t)), strict=True
            ):
                worst = max(worst, abs(drive.position - want))
    assert h.master.faults == ()
    assert worst < 0.005  # rad: a feasible trajectory is followed with a few cycles of lag
    assert h.master.status().setpoint_fresh


def test_watchdog_ramps_to_neutral_within_the_limits_then_holds(enabled):
    h = enabled
    for _ in range(600):
        setpoint(h, 0.5, 0.2)
        h.step()
    last_setpoint_at = h.clock()
    start = len(h.frames)
    h.step(600)
    yaw = [t for _, t in h.rpdos(YAW, start)]
    cfg = h.config.drive('yaw')
    per_cycle = cfg.limits.max_velocity * h.dt * cfg.scaling.counts_per_rad + 1
    # The last setpoint is 2 cycles old at the first RPDO recorded here; the joint holds
    # until it is setpoint_timeout old, then ramps.
    first_change = next(i for i, t in enumerate(yaw) if t != yaw[0])
    assert abs((first_change + 1) * h.dt - h.config.setpoint_timeout) <= h.dt + 1e-9
    assert all(abs(b - a) <= per_cycle for a, b in pairwise(yaw))
    # Monotone: the ramp to neutral never passes it (one count of rounding).
    assert all(b <= a + 1 for a, b in pairwise(yaw))
    assert yaw[-50:] == [cfg.scaling.to_counts(0.0)] * 50  # at neutral, holding
    assert h.clock() - last_setpoint_at > h.config.setpoint_timeout
    assert not h.master.status().setpoint_fresh
    assert h.master.faults == ()
    assert abs(h.master.status().drives[1].position) < 1e-4


def test_a_setpoint_beyond_the_range_is_clamped(enabled):
    h = enabled
    start = len(h.frames)
    for _ in range(1500):
        setpoint(h, 50.0, -50.0, 100.0, -100.0)
        h.step()
    for joint, node in (('yaw', YAW), ('crank', CRANK)):
        low, high = h.config.drive(joint).counts_range
        targets = [t for _, t in h.rpdos(node, start)]
        assert all(low <= t <= high for t in targets)
        assert targets[-1] in (low, high)
    assert h.master.faults == ()


def test_a_step_in_the_setpoint_becomes_a_ramp(enabled):
    h = enabled
    start = len(h.frames)
    for _ in range(400):
        setpoint(h, 1.0, 0.0)
        h.step()
    yaw = [t for _, t in h.rpdos(YAW, start)]
    cfg = h.config.drive('yaw')
    assert (
        max(abs(b - a) for a, b in pairwise(yaw))
        <= cfg.limits.max_velocity * h.dt * cfg.scaling.counts_per_rad + 1
    )
    assert yaw[-1] == cfg.scaling.to_counts(1.0)


@pytest.mark.parametrize(
    'names, positions, velocities, message',
    [
        (['yaw', 'crank'], [math.nan, 0.0], [], 'not finite'),
        (['yaw', 'crank'], [0.0, math.inf], [], 'not finite'),
        (['yaw', 'crank'], [0.0, 0.0], [0.0, -math.inf], 'velocity is not finite'),
        (['yaw'], [0.0], [], "'crank' missing"),
        (['yaw', 'crank'], [0.0], [], '2 names but 1 positions'),
        (['yaw', 'crank'], [0.0, 0.0], [0.0], '1 velocities'),
        (['yaw', 'yaw'], [0.0, 0.0], [], 'duplicated'),
    ],
)
def test_malformed_setpoints_are_refused(names, positions, velocities, message):
    with pytest.raises(SetpointError, match=message):
        parse_setpoint(names, positions, velocities, 0.0)


def test_extra_joints_are_ignored_and_order_does_not_matter():
    sp = parse_setpoint(['coupler', 'crank', 'yaw'], [9.0, 0.1, 0.2], [], 0.0)
    assert sp.positions == {'yaw': 0.2, 'crank': 0.1} and sp.velocities == {
        'yaw': 0.0,
        'crank': 0.0,
    }


# A stream of setpoints: each a (yaw, crank, yaw velocity, crank velocity, cycles held,
# then silent cycles), anything from in-range to far beyond and back.
_angle = st.floats(-8.0, 8.0, allow_nan=False)
_rate = st.floats(-20.0, 20.0, allow_nan=False)
_stream = st.lists(
    st.tuples(_angle, _angle, _rate, _rate, st.integers(1, 40), st.integers(0, 40)),
    min_size=1,
    max_size=8,
)


@pytest.fixture(scope='module')
def shared_enabled():
    h = Harness()
    h.start_up()
    h.enable()
    yield h
    h.close()


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(stream=_stream)
def test_rpdo_targets_stay_in_the_envelope_whatever_the_stream(shared_enabled, stream):
    h = shared_enabled
    start = len(h.frames)
    for yaw, crank, yaw_rate, crank_rate, held, silent in stream:
        for _ in range(held):
            setpoint(h, yaw, crank, yaw_rate, crank_rate)
            h.step()
        h.step(silent)
    assert h.master.faults == ()
    for joint, node in (('yaw', YAW), ('crank', CRANK)):
        cfg = h.config.drive(joint)
        per_rad = cfg.scaling.counts_per_rad
        low, high = cfg.counts_range
        targets = [t for _, t in h.rpdos(node, max(0, start - 30))]
        assert all(low <= t <= high for t in targets)
        steps = [b - a for a, b in pairwise(targets)]
        assert all(abs(s) <= cfg.limits.max_velocity * h.dt * per_rad + 1 for s in steps)
        accel_limit = cfg.limits.max_acceleration * h.dt**2 * per_rad
        assert all(abs(b - a) <= accel_limit + 2 for a, b in pairwise(steps))


# ---------------------------------------------------------------------------- supervision
def quick_stopped(h, cycles=100):
    h.step(cycles)
    start = len(h.frames)
    h.step(3)
    for joint, node in (('yaw', YAW), ('crank', CRANK)):
        assert {cw for cw, _ in h.rpdos(node, start)} == {QUICK_STOP}, joint
    return fault_causes(h)


def test_lost_heartbeat_quick_stops_both_drives(enabled):
    h = enabled
    setpoint(h, 0.3, 0.1)
    h.step(50)
    h.drives.inject_fault('crank', FaultKind.HEARTBEAT_SILENCE)
    h.step(round(0.3 / h.dt) - 30)  # within the timeout (3 x 100 ms) nothing happens
    assert h.master.faults == ()
    causes = quick_stopped(h)
    assert causes[0] == (FaultCause.HEARTBEAT_LOST, 'crank')
    assert sim_state(h, 'yaw') is Cia402State.QUICK_STOP_ACTIVE
    assert 'crank (node 2): heartbeat lost' in str(h.master.faults[0])
    assert h.faults == list(h.master.faults)  # each reported once through on_fault


def test_missing_tpdo_after_exactly_the_configured_cycles(enabled):
    h = enabled
    h.drives.inject_fault('yaw', FaultKind.TPDO_SILENCE)
    h.step(h.config.tpdo_missing_cycles)
    assert h.master.faults == ()
    h.step()
    assert fault_causes(h)[0] == (FaultCause.TPDO_MISSING, 'yaw')
    quick_stopped(h)


def test_emcy_quick_stops_with_its_code(enabled):
    h = enabled
    h.drives.inject_fault('yaw', FaultKind.EMCY)
    causes = quick_stopped(h)
    assert causes[0] == (FaultCause.EMCY, 'yaw')
    assert '0x2310' in str(h.master.faults[0])
    assert sim_state(h, 'crank') is Cia402State.QUICK_STOP_ACTIVE


def test_a_jammed_joint_is_a_following_error(enabled):
    h = enabled
    h.drives.inject_fault('yaw', FaultKind.JAM)
    for _ in range(200):
        setpoint(h, 1.0, 0.0)
        h.step()
        if h.master.faults:
            break
    assert (FaultCause.FOLLOWING_ERROR, 'yaw') in fault_causes(h)
    quick_stopped(h)


def test_error_passive_bus_quick_stops(enabled):
    h = enabled
    h.spy_bus.send(
        can.Message(
            arbitration_id=CAN_ERR_CRTL,
            is_error_frame=True,
            data=bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0]),
        )
    )
    assert quick_stopped(h)[0] == (FaultCause.BUS_ERROR_PASSIVE, None)
    assert h.master.status().bus_state == 'error passive'


def test_a_bus_that_fails_to_send_is_down(enabled):
    h = enabled
    h.master_bus.shutdown()  # every send raises CanOperationError from now on
    h.step(2)
    assert fault_causes(h)[0] == (FaultCause.BUS_DOWN, None)
    assert h.master.status().bus_state.startswith('down: ')


def test_a_drive_stopped_by_nmt_is_reported(enabled):
    h = enabled
    h.spy_bus.send(
        can.Message(arbitration_id=0, data=encode_nmt(0x02, CRANK), is_extended_id=False)
    )
    causes = quick_stopped(h, cycles=40)
    # The drive reacts to NMT stop per 0x6007 (fault, EMCY 0x8130) and then goes silent.
    assert causes[0] in (
        (FaultCause.EMCY, 'crank'),
        (FaultCause.TPDO_MISSING, 'crank'),
        (FaultCause.NMT_STATE, 'crank'),
    )
    h.step(100)
    assert (FaultCause.NMT_STATE, 'crank') in fault_causes(h)


def test_a_drive_leaving_operation_enabled_is_reported(enabled):
    h = enabled
    # Someone else's SDO download of controlword 0x07 (disable operation) to the yaw drive.
    h.spy_bus.send(
        can.Message(
            arbitration_id=0x601,
            is_extended_id=False,
            data=bytes([0x2B, 0x40, 0x60, 0x00, 0x07, 0x00, 0, 0]),
        )
    )
    assert quick_stopped(h, cycles=5)[0] == (FaultCause.DRIVE_DISABLED, 'yaw')


def test_never_enables_a_drive_outside_its_range():
    h = Harness(platform_params(sim__yaw__initial_position=3.3))
    try:
        h.start_up()
        h.master.start_cycle()
        h.master.request_enable()
        h.step(100)
        assert fault_causes(h) == [(FaultCause.POSITION_OUT_OF_RANGE, 'yaw')]
        assert h.master.phase is not MasterPhase.ENABLED
        assert sim_state(h, 'yaw') is not Cia402State.OPERATION_ENABLED
    finally:
        h.close()


# ---------------------------------------------------------------------------- latch, recover
def test_fault_stays_latched_until_recover(enabled):
    h = enabled
    h.drives.inject_fault('yaw', FaultKind.HEARTBEAT_SILENCE)
    h.step(100)
    h.drives.clear_injected_faults('yaw')  # the cause is gone ...
    causes = quick_stopped(h, cycles=200)  # ... but the quick stop holds
    assert causes[0] == (FaultCause.HEARTBEAT_LOST, 'yaw')
    h.blocking(h.master.recover)
    assert h.master.faults == ()
    assert h.master.phase is MasterPhase.ENABLED
    for joint in ('yaw', 'crank'):
        assert sim_state(h, joint) is Cia402State.OPERATION_ENABLED
    for _ in range(300):
        setpoint(h, 0.2, 0.0)
        h.step()
    assert abs(h.master.status().drives[0].position - 0.2) < 1e-3


def test_recover_after_a_drive_fault_resets_it_with_a_rising_edge(enabled):
    h = enabled
    h.drives.inject_fault('crank', FaultKind.EMCY)
    h.step(100)
    assert sim_state(h, 'crank') is Cia402State.FAULT
    start = len(h.frames)
    h.blocking(h.master.recover)
    words = [cw for cw, _ in h.rpdos(CRANK, start)]
    assert 0x80 in words and words[words.index(0x80) - 1] & 0x80 == 0
    assert 15 in h.drives['crank'].transitions
    assert h.master.phase is MasterPhase.ENABLED and h.master.faults == ()


def test_recover_refuses_while_the_cause_holds(enabled):
    h = enabled
    h.drives.inject_fault('yaw', FaultKind.TPDO_SILENCE)
    h.step(20)
    with pytest.raises(MasterError, match='TPDO1 missing'):
        h.blocking(h.master.recover, 1.0)
    assert (FaultCause.TPDO_MISSING, 'yaw') in fault_causes(h)


def test_halt_latches_until_recover(enabled):
    h = enabled
    setpoint(h, 0.4, 0.1)
    h.step(100)
    h.master.halt()
    assert quick_stopped(h)[0] == (FaultCause.HALT_REQUESTED, None)
    h.blocking(h.master.recover)
    assert h.master.phase is MasterPhase.ENABLED


def test_disable_brakes_then_switches_off(enabled):
    h = enabled
    for _ in range(100):
        setpoint(h, 1.0, 0.0)
        h.step()
    start = len(h.frames)
    h.master.request_stop()
    h.step(400)
    assert h.master.phase is MasterPhase.CONFIGURED
    assert sim_state(h, 'yaw') is Cia402State.SWITCH_ON_DISABLED
    yaw = [t for _, t in h.rpdos(YAW, start)]
    cfg = h.config.drive('yaw')
    accel = [c - 2 * b + a for a, b, c in zip(yaw, yaw[1:], yaw[2:], strict=False)]
    assert (
        max(map(abs, accel[:100]))
        <= cfg.limits.max_acceleration * h.dt**2 * cfg.scaling.counts_per_rad + 2
    )  # braked within the acceleration limit
    assert h.master.faults == ()


# ---------------------------------------------------------------------------- real threads
def threaded(params, **changes):
    channel = f'threaded-{time.monotonic_ns()}'
    sim_bus = can.Bus(interface='virtual', channel=channel)
    master_bus = can.Bus(
        interface='virtual',
        channel=channel,
        receive_own_messages=bool(changes.get('use_bcm_sync')),
    )
    config = replace(MasterConfig.from_parameters(params), **changes)
    drives = SimulatedDrives.from_parameters(sim_bus, params)
    master = DriveMaster(master_bus, config)
    return sim_bus, master_bus, drives, master


@contextmanager
def threaded_enabled(use_bcm_sync):
    """Master and drives on their real threads, started up and enabled."""
    sim_bus, master_bus, drives, master = threaded(relaxed_params(), use_bcm_sync=use_bcm_sync)
    runner = CycleRunner(master, period=master.config.cycle_period)
    try:
        drives.start(priority=master.config.realtime_priority)  # as the master's threads
        master.open()
        runner.start()
        master.start_up()
        master.start_cycle()
        master.enable(timeout=3.0)
        yield drives, master
    finally:
        runner.stop()
        master.close()
        drives.close()
        sim_bus.shutdown()
        master_bus.shutdown()


@pytest.mark.parametrize('use_bcm_sync', [False, True], ids=['python-sync', 'periodic-sync'])
def test_threaded_start_up_follow_and_disable(use_bcm_sync):
    with threaded_enabled(use_bcm_sync) as (drives, master):
        deadline = time.monotonic() + 20.0  # a guard against a hang, not a timing
        while True:
            master.set_setpoint(parse_setpoint(['yaw', 'crank'], [0.2, -0.1], [], master.clock()))
            status = master.status()
            if (
                abs(status.drives[0].position - 0.2) < 0.005
                and abs(status.drives[1].position + 0.1) < 0.005
            ):
                break
            assert time.monotonic() < deadline, status
            time.sleep(0.01)
        assert status.faults == ()
        master.disable(timeout=3.0)
        assert drives['yaw'].state is Cia402State.SWITCH_ON_DISABLED


def test_periodic_sync_that_stops_is_missed():
    with threaded_enabled(use_bcm_sync=True) as (_drives, master):
        master._sync_task.stop()  # the kernel task gone (its socket closed)
        deadline = time.monotonic() + 2.0
        while not master.faults and time.monotonic() < deadline:
            time.sleep(0.01)
        assert master.faults[0].cause is FaultCause.SYNC_MISSING


# ---------------------------------------------------------------------------- the kernel's SYNC
class KernelSync:
    """The kernel's periodic SYNC (BCM mode) in a deterministic harness.

    The master's own periodic task is stopped and this bus sends each SYNC instead,
    stamped on a manual wall clock (the frames' time base) that the master reads too, so
    a SYNC's age when the master reads it is exact. ``cycle()`` is one undisturbed
    cycle; ``stall(n)`` is ``n`` SYNCs that the drives answer while the master's
    process does not run, then the master reading them all at once.
    """

    def __init__(self, h: Harness) -> None:
        self.h = h
        self.wall = ManualClock(1000.0)
        h.master.wall_clock = self.wall
        self.bus = can.Bus(interface='virtual', channel=h.channel, preserve_timestamps=True)

    def start(self) -> None:
        self.h.master.start_cycle()
        self.h.master._sync_task.stop()  # the test's SYNC source instead of the task's

    def _sync(self) -> None:
        self.h.clock.advance(self.h.dt)
        self.wall.advance(self.h.dt)
        self.bus.send(
            can.Message(
                arbitration_id=SYNC_COB_ID, data=b'', timestamp=self.wall(), is_extended_id=False
            )
        )
        self.h.drives.step()

    def cycle(self, cycles: int = 1) -> None:
        for _ in range(cycles):
            self._sync()
            self.h.master.poll()
            self.h.master.tick()
            self.h._record()

    def stall(self, cycles: int) -> None:
        for _ in range(cycles):
            self._sync()
            self.h._record()
        self.h.master.poll()
        self.h.master.tick()
        self.h._record()

    def close(self) -> None:
        self.bus.shutdown()


@pytest.fixture
def kernel_sync():
    h = Harness(use_bcm_sync=True)
    kernel = KernelSync(h)
    try:
        h.start_up()
        kernel.start()
        h.master.request_enable()
        for _ in range(200):
            kernel.cycle()
            if h.master.phase is MasterPhase.ENABLED:
                break
        assert h.master.phase is MasterPhase.ENABLED, h.master.status()
        yield h, kernel
    finally:
        kernel.close()
        h.close()


def test_a_stalled_master_answers_only_the_sync_it_sees_in_time(kernel_sync):
    # The driver's process stalls for 20 cycles while the platform yaws at 0.3 rad/s; the
    # kernel keeps sending SYNC and the drives keep answering (and hold their target).
    # The 19 SYNCs the driver then reads late get no RPDO: an RPDO for each would have
    # advanced the limiter 20 cycles in a burst, and a drive, which applies only the last
    # RPDO it holds at a SYNC, would have taken them as one step of 20 cycles' motion
    # (25 000 counts, past the 20 000-count following-error window).
    h, kernel = kernel_sync
    cfg = h.config.drive('yaw')
    speed = 0.3  # rad/s
    per_cycle = speed * h.dt * cfg.scaling.counts_per_rad
    t = 0.0

    def ramp(cycles: int = 1, stall: int = 0) -> None:
        nonlocal t
        for _ in range(cycles):
            setpoint(h, speed * t, 0.0, yaw_velocity=speed)
            kernel.stall(stall) if stall else kernel.cycle()
            t += h.dt * max(stall, 1)

    ramp(200)  # at speed
    drive = h.drives['yaw']
    start = len(h.frames)
    before = h.rpdos(YAW)[-1][1]  # the drive holds it through the stall
    ramp(stall=20)
    assert len(h.rpdos(YAW, start)) == 1  # the one for the SYNC seen in time
    assert h.master.status().late_syncs == 19
    ramp()  # the drives apply it
    step = drive.value(ObjectIndex.TARGET_POSITION) - before
    assert 0 < step <= 1.01 * per_cycle + 1
    ramp(100)  # it follows on, one RPDO per SYNC, catching up within the limits
    targets = [t for _, t in h.rpdos(YAW, start)]
    limit = cfg.limits.max_velocity * h.dt * cfg.scaling.counts_per_rad
    assert all(0 <= b - a <= limit + 1 for a, b in pairwise(targets))
    assert h.master.faults == ()  # 80 ms: within the SYNC and TPDO1 supervision


def test_syncs_seen_only_late_count_as_missing_and_the_quick_stop_still_goes_out(kernel_sync):
    # A master that reads every SYNC over a cycle late (here: its wall clock 1.5 cycles
    # ahead) never sends a motion RPDO in time: after sync_timeout that is SYNC_MISSING,
    # and the quick stop is sent on the late SYNCs all the same.
    h, kernel = kernel_sync
    h.master.wall_clock = lambda: kernel.wall() + 1.5 * h.dt
    start = len(h.frames)
    cycles = math.ceil(h.config.sync_timeout / h.dt) + 2
    kernel.cycle(cycles)
    assert [f.cause for f in h.master.faults] == [FaultCause.SYNC_MISSING]
    assert 'in time' in h.master.faults[0].detail
    words = [w for w, _ in h.rpdos(YAW, start)]
    assert words and set(words) == {QUICK_STOP}  # no motion RPDO was sent late
    kernel.cycle(5)
    assert sim_state(h, 'yaw') is Cia402State.QUICK_STOP_ACTIVE


# ---------------------------------------------------------------------------- config
def test_interpolation_period_encodings():
    assert interpolation_period(0.004) == (4, -3)
    assert interpolation_period(0.001) == (1, -3)
    with pytest.raises(ValueError):
        interpolation_period(0.0041234567)


def test_config_refuses_clashing_node_ids_and_bad_times():
    params = platform_params(drives__crank__node_id=1)
    with pytest.raises(ValueError, match='node ids must differ'):
        MasterConfig.from_parameters(params)
    with pytest.raises(ValueError, match='cycle_period'):
        MasterConfig.from_parameters(platform_params(can__cycle_period=0.5))
    with pytest.raises(ValueError):
        MasterConfig.from_parameters(platform_params(driver__quick_stop_option=42))


def test_counts_range_follows_direction():
    config = MasterConfig.from_parameters(platform_params())
    crank = config.drive('crank')  # direction -1: the upper angle is the lower count
    low, high = crank.counts_range
    assert low == crank.scaling.to_counts(crank.limits.range.upper)
    assert high == crank.scaling.to_counts(crank.limits.range.lower)
    assert crank.clamp_counts(10**9) == high


def test_a_late_cycle_is_followed_a_full_period_later_never_by_a_burst():
    # A cycle thread held up (here: the master's lock held for half a period to five
    # periods, as a starved thread would be) sends its SYNC late; the next SYNC comes a
    # full period after it, not at once to catch up: the drives never get two targets a
    # fraction of a period apart. The spacing is measured on the bus's own timestamps.
    params = relaxed_params()
    channel = f'late-{time.monotonic_ns()}'
    master_bus = can.Bus(interface='virtual', channel=channel)
    spy = can.Bus(interface='virtual', channel=channel)
    config = MasterConfig.from_parameters(params)
    master = DriveMaster(master_bus, config)
    period = config.cycle_period
    runner = CycleRunner(master, period=period, priority=0)
    try:
        with master._lock:
            master._cycling = True  # SYNC/RPDO cycling without drives: only the timing
        runner.start()
        time.sleep(20 * period)
        for stall in (0.5, 0.6, 0.7, 0.8, 5.0) * 2:  # periods: late by less than one, and more
            with master._lock:
                time.sleep(stall * period)
            time.sleep(10.3 * period)
        runner.stop()
        syncs = []
        while (msg := spy.recv(timeout=0.0)) is not None:
            if msg.arbitration_id == 0x080:
                syncs.append(msg.timestamp)
    finally:
        runner.stop()
        master.close()
        spy.shutdown()
        master_bus.shutdown()
    gaps = np.diff(syncs)
    assert len(syncs) > 100 and gaps.max() > 4 * period  # the stalls happened
    assert gaps.min() >= (1.0 - LATE_FRACTION) * period * 0.9, sorted(gaps)[:5]
    assert runner.late_cycles >= 2


def test_work_after_the_sync_does_not_move_the_next_one():
    # The deadlines follow the SYNC's own time: a cycle whose RPDOs go out slowly after
    # its SYNC (here 0.3 of a period each, as a thread preempted between its sends) is
    # not a late cycle, and the SYNCs stay on the grid. Measured after the RPDOs, as
    # before, every cycle looked 0.6 period late and the period grew to 1.6 of its own.
    params = relaxed_params()
    channel = f'slow-rpdo-{time.monotonic_ns()}'
    master_bus = can.Bus(interface='virtual', channel=channel)
    spy = can.Bus(interface='virtual', channel=channel)
    config = MasterConfig.from_parameters(params)
    master = DriveMaster(master_bus, config)
    period = config.cycle_period
    send = master_bus.send

    def slow_after_sync(message, timeout=None):
        send(message, timeout)
        if message.arbitration_id != 0x080:
            time.sleep(0.3 * period)

    master_bus.send = slow_after_sync
    runner = CycleRunner(master, period=period, priority=0)
    try:
        with master._lock:
            master._cycling = True  # SYNC/RPDO cycling without drives: only the timing
        runner.start()
        time.sleep(200 * period)
        runner.stop()
        syncs = []
        while (msg := spy.recv(timeout=0.0)) is not None:
            if msg.arbitration_id == 0x080:
                syncs.append(msg.timestamp)
    finally:
        runner.stop()
        master.close()
        spy.shutdown()
        master_bus.shutdown()
    # The grid: SYNC k within the rebasing fraction of start + k periods, for most k
    # (a loaded test machine may still hold a few back; those rebase, as they should).
    assert len(syncs) > 100
    mean_period = (syncs[-1] - syncs[0]) / (len(syncs) - 1)
    assert mean_period < (1.0 + LATE_FRACTION) * period, mean_period / period

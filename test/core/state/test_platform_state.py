"""PlatformStateTracker: frames synthesised from a known truth, recovered; foreign traffic
(including the real CANopen traces of shared/extdata) ignored; bad frames counted."""

import heapq
import math
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spheroplat_ros.core.can.canopen_ids import NmtState
from spheroplat_ros.core.can.cia402 import Cia402Error, Cia402State, decode_state
from spheroplat_ros.core.can.pdo import encode_emcy, encode_heartbeat, encode_tpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.motion.kinematics import (
    JOINT_NAMES,
    LinkageGeometry,
    PlatformKinematics,
    UnreachableError,
)
from spheroplat_ros.core.state.platform_state import (
    FrameKind,
    PlatformStateTracker,
    VelocityEstimator,
    passive_joint_rates,
)

from conftest import EXTDATA

TRACES = EXTDATA / 'canopen' / 'hilch_traces'
OPERATION_ENABLED = 0x1627  # statusword: operation enabled, remote, target reached, CSP
PARAMS = load_parameters()
KIN = PlatformKinematics(LinkageGeometry.from_parameters(PARAMS))
CRANK_LO, CRANK_HI = KIN.crank_limits(PARAMS['limits.tilt'])
SCALING = {j: JointScaling.from_parameters(PARAMS, j) for j in ('yaw', 'crank')}
NODE = {j: int(PARAMS[f'drives.{j}.node_id']) for j in ('yaw', 'crank')}
TPDO1 = {j: 0x180 + NODE[j] for j in NODE}


def tracker(**overrides) -> PlatformStateTracker:
    return PlatformStateTracker.from_parameters({**PARAMS, **overrides})


def tpdo(joint: str, angle: float, t: float, statusword: int = OPERATION_ENABLED):
    """A drive's TPDO1 frame for a true joint angle (rad) at time t (s)."""
    return TPDO1[joint], encode_tpdo1(statusword, SCALING[joint].to_counts(angle)), t


def feed_pose(tr: PlatformStateTracker, yaw: float, crank: float, t: float) -> None:
    for joint, angle in (('yaw', yaw), ('crank', crank)):
        assert tr.feed(*tpdo(joint, angle, t)) is FrameKind.TPDO1


def check_state_matches_truth(state, yaw: float, crank: float) -> None:
    """Joint angles to half a count; everything derived within what half a count moves."""
    res = {j: SCALING[j].resolution_rad for j in SCALING}
    assert abs(state.joint('yaw')[0] - yaw) <= res['yaw'] / 2 + 1e-12
    assert abs(state.joint('crank')[0] - crank) <= res['crank'] / 2 + 1e-12
    # Independent reference: the kinematics core at the true angles. A count moves the
    # head by at most (lever ≈ h + l1 + 1 m) × angle, which bounds the tolerance.
    lever = KIN.geometry.head_height + KIN.geometry.input_crank + 1.0
    tol = lever * (res['yaw'] + res['crank'])
    np.testing.assert_allclose(state.head_position, KIN.head_position(yaw, crank), atol=tol)
    np.testing.assert_allclose(state.chair_orientation, KIN.chair_quaternion(yaw, crank), atol=tol)
    coupler, output = KIN.passive_joints(crank)
    assert state.joint('coupler')[0] == pytest.approx(float(coupler), abs=tol)
    assert state.joint('output_crank')[0] == pytest.approx(float(output), abs=tol)
    assert state.head_deviation == pytest.approx(float(KIN.head_deviation(crank)), abs=tol)
    assert state.tilt == pytest.approx(float(KIN.tilt(crank)), abs=tol)


def test_nothing_before_both_drives_have_spoken():
    tr = tracker()
    assert tr.platform_state() is None and tr.active_joints() is None
    tr.feed(*tpdo('yaw', 0.1, 0.0))
    assert tr.platform_state() is None
    tr.feed(*tpdo('crank', 0.1, 0.0))
    assert tr.platform_state() is not None


@settings(max_examples=60, deadline=None)
@given(yaw=st.floats(-3.0, 3.0), crank=st.floats(CRANK_LO, CRANK_HI))
def test_joint_angles_recovered_to_the_encoder_resolution(yaw, crank):
    tr = tracker()
    feed_pose(tr, yaw, crank, 1.0)
    state = tr.platform_state()
    assert state.joint_names == JOINT_NAMES
    check_state_matches_truth(state, yaw, crank)


@pytest.mark.parametrize('crank', [CRANK_LO, 0.0, CRANK_HI])
def test_tilt_limit_poses_and_head_sphere_flag(crank):
    tr = tracker()
    feed_pose(tr, 0.5, crank, 0.0)
    state = tr.platform_state()
    check_state_matches_truth(state, 0.5, crank)
    assert abs(state.tilt) <= PARAMS['limits.tilt'] + 1e-6
    assert state.head_within_radius == (state.head_deviation <= PARAMS['limits.head_radius'])
    # Moving the radius moves the flag, not the deviation.
    tr.head_radius = state.head_deviation + 1e-3
    assert tr.platform_state().head_within_radius
    if state.head_deviation > 1e-3:
        tr.head_radius = state.head_deviation - 1e-3
        assert not tr.platform_state().head_within_radius


def test_signs_of_the_published_pose():
    """A person sits on this: positive crank tilts the chair by the kinematics' sign, and
    positive yaw turns a forward head offset toward +y (counter-clockwise from above)."""
    tr = tracker()
    crank = CRANK_HI * 0.5
    feed_pose(tr, math.pi / 2, crank, 0.0)
    state = tr.platform_state()
    assert np.sign(state.tilt) == np.sign(float(KIN.tilt(crank))) != 0
    plane_head_x = float(KIN.forward(crank).head[0])
    # At yaw = +90° the plane's forward axis is base_link's +y.
    assert state.head_position[1] == pytest.approx(plane_head_x, abs=1e-6)
    assert state.head_position[0] == pytest.approx(0.0, abs=1e-6)


# ---------------------------------------------------------------------- velocity
@settings(max_examples=60, deadline=None)
@given(
    rate=st.floats(-1.5, 1.5),
    period=st.floats(0.001, 0.05),
    n=st.integers(2, 8),
    start=st.floats(-0.5, 0.5),
)
def test_constant_velocity_recovered_within_the_quantisation_bound(rate, period, n, start):
    tr = tracker(**{'state.velocity_samples': n})
    times = [10.0 + k * period for k in range(n + 3)]
    for t in times:
        feed_pose(tr, start + rate * (t - times[0]), 0.1 + 0.1 * rate * (t - times[0]), t)
    window = np.array(times[-n:])
    dt = window - window.mean()
    for joint, true_rate in (('yaw', rate), ('crank', 0.1 * rate)):
        # Each sample is off by at most half a count: the slope by at most this.
        bound = SCALING[joint].resolution_rad / 2 * np.abs(dt).sum() / np.dot(dt, dt)
        assert abs(tr.velocity(joint) - true_rate) <= bound + 1e-9


@settings(max_examples=40, deadline=None)
@given(
    a=st.floats(-5, 5),
    b=st.floats(-5, 5),
    c=st.floats(-5, 5),
    n=st.integers(2, 9),
    period=st.floats(1e-3, 0.1),
)
def test_least_squares_slope_is_the_derivative_at_the_window_mean_time(a, b, c, n, period):
    est = VelocityEstimator(samples=n, max_gap=1.0)
    times = [k * period for k in range(n + 2)]
    for t in times:
        est.add(t, a + b * t + c * t * t)
    mean_t = float(np.mean(times[-n:]))
    assert est.velocity == pytest.approx(b + 2 * c * mean_t, rel=1e-6, abs=1e-6)


def test_velocity_degenerate_cases():
    est = VelocityEstimator(samples=4, max_gap=0.5)
    assert est.velocity == 0.0 and not est.valid
    est.add(1.0, 0.3)  # a single sample: no slope, no NaN
    assert est.velocity == 0.0 and not est.valid
    est.add(1.0, 0.4)  # same timestamp: replaces, no division by zero
    assert est.velocity == 0.0 and not est.valid
    est.add(1.1, 0.5)
    assert est.velocity == pytest.approx(1.0)
    est.add(0.5, 0.0)  # time went back (a log restarted): new window
    assert not est.valid and est.restarts == 1
    est.add(0.6, 0.2)
    assert est.velocity == pytest.approx(2.0)
    est.add(5.0, 9.0)  # a gap longer than max_gap: the old samples say nothing now
    assert not est.valid and est.restarts == 2
    with pytest.raises(ValueError):
        VelocityEstimator(samples=1, max_gap=0.5)


def test_single_sample_gives_zero_velocity_and_finite_state():
    tr = tracker()
    feed_pose(tr, 0.2, 0.1, 3.0)
    state = tr.platform_state()
    assert state.velocities == (0.0, 0.0, 0.0, 0.0)
    assert not state.velocity_valid
    assert all(math.isfinite(v) for v in (*state.positions, *state.head_position))


@pytest.mark.parametrize('crank', [CRANK_LO * 0.9, -0.2, 0.0, 0.3, CRANK_HI * 0.9])
def test_passive_joint_rates_match_finite_differences(crank):
    step = 1e-6
    lo = np.array(KIN.passive_joints(crank - step), dtype=float)
    hi = np.array(KIN.passive_joints(crank + step), dtype=float)
    expected = (hi - lo) / (2 * step) * 0.7
    np.testing.assert_allclose(passive_joint_rates(KIN, crank, 0.7), expected, atol=1e-6)


def test_passive_joint_velocities_published_with_the_crank_rate():
    tr = tracker(**{'state.velocity_samples': 2})
    feed_pose(tr, 0.0, 0.10, 0.0)
    feed_pose(tr, 0.0, 0.11, 0.01)
    state = tr.platform_state()
    crank, crank_rate = state.joint('crank')
    assert crank_rate == pytest.approx(1.0, abs=SCALING['crank'].resolution_rad / 0.01)
    expected = passive_joint_rates(KIN, crank, crank_rate)
    assert state.joint('coupler')[1] == pytest.approx(expected[0])
    assert state.joint('output_crank')[1] == pytest.approx(expected[1])


# ---------------------------------------------------------------------- foreign traffic
def _is_drive_id(arbitration_id: int) -> bool:
    return any(
        arbitration_id in (base + n for n in NODE.values()) for base in (0x180, 0x080, 0x700)
    )


@settings(max_examples=300, deadline=None)
@given(arbitration_id=st.integers(0, 0x7FF), data=st.binary(max_size=8), remote=st.booleans())
def test_any_standard_frame_is_taken_or_ignored_or_refused_never_a_crash(
    arbitration_id, data, remote
):
    tr = tracker()
    feed_pose(tr, 0.3, 0.2, 0.0)
    before = tr.platform_state()
    kind = tr.feed(arbitration_id, data, 0.001, is_remote_frame=remote)
    if arbitration_id == 0x080 and not remote:
        assert kind is FrameKind.SYNC
        assert tr.platform_state() == before
    elif remote or not _is_drive_id(arbitration_id):
        assert kind is FrameKind.IGNORED
        assert tr.platform_state() == before
    elif kind is not FrameKind.TPDO1:
        assert tr.platform_state() == before


@settings(max_examples=100, deadline=None)
@given(arbitration_id=st.integers(0, 0x1FFFFFFF), data=st.binary(max_size=8))
def test_extended_ids_are_never_the_drives(arbitration_id, data):
    tr = tracker()
    assert tr.feed(arbitration_id, data, 0.0, is_extended_id=True) is FrameKind.IGNORED
    assert tr.feed(0x181, data, 0.0, is_error_frame=True) is FrameKind.IGNORED
    assert not tr.ready


@pytest.mark.parametrize('length', [0, 1, 5, 7, 8])
def test_a_tpdo1_of_the_wrong_length_is_counted_and_not_trusted(length):
    tr = tracker()
    feed_pose(tr, 0.3, 0.2, 0.0)
    before = tr.platform_state()
    good = encode_tpdo1(OPERATION_ENABLED, SCALING['yaw'].to_counts(1.0))
    bad = (good + bytes(8))[:length]
    assert tr.feed(TPDO1['yaw'], bad, 0.01) is FrameKind.MALFORMED
    assert tr.platform_state() == before
    assert tr.drives['yaw'].malformed == 1 and tr.counters.malformed == 1
    report = tr.report()
    assert report['malformed frames'] == '1'
    assert f'{length}' in report[f'yaw (node {NODE["yaw"]}) last malformed']


def test_drive_heartbeat_emcy_and_power_state_are_reported():
    tr = tracker()
    yaw = NODE['yaw']
    assert tr.feed(0x700 + yaw, encode_heartbeat(NmtState.OPERATIONAL), 0.0) is FrameKind.HEARTBEAT
    assert tr.feed(0x080 + yaw, encode_emcy(0x8611, 0x20), 0.0) is FrameKind.EMCY
    assert tr.feed(0x700 + yaw, b'\x05\x00', 0.0) is FrameKind.MALFORMED
    assert tr.feed(0x700 + yaw, b'\x33', 0.0) is FrameKind.MALFORMED  # no such NMT state
    tr.feed(*tpdo('yaw', 0.0, 0.0, statusword=0x0008))  # fault
    drive = tr.drives['yaw']
    assert drive.nmt_state is NmtState.OPERATIONAL
    assert drive.last_emcy.error_code == 0x8611
    assert drive.power_state is Cia402State.FAULT
    assert drive.malformed == 2
    report = tr.report()
    assert report[f'yaw (node {yaw}) last EMCY'] == 'following error'
    assert report[f'yaw (node {yaw}) power state'] == 'fault'


def test_unknown_statusword_keeps_the_position_and_is_counted():
    tr = tracker()
    statusword = 0x0002  # 'switched on' alone: no CiA 402 state shows it
    with pytest.raises(Cia402Error):
        decode_state(statusword)
    tr.feed(*tpdo('yaw', 0.25, 0.0, statusword=statusword))
    assert tr.drives['yaw'].power_state is None
    assert tr.drives['yaw'].unknown_statusword == 1
    assert tr.drives['yaw'].position == pytest.approx(0.25, abs=SCALING['yaw'].resolution_rad)


# A linkage with limited crank travel (the shipped drag link turns a full circle).
LIMITED_TRAVEL = {
    'geometry.ground_link': 0.5,
    'geometry.input_crank': 0.5,
    'geometry.coupler': 0.9,
    'geometry.output_crank': 0.5,
}


def test_a_crank_the_linkage_cannot_take_raises_rather_than_inventing_a_pose():
    tr = tracker(**LIMITED_TRAVEL)
    kin = PlatformKinematics(LinkageGeometry.from_parameters({**PARAMS, **LIMITED_TRAVEL}))
    lo, hi = kin.reachable_crank
    assert hi - lo < 2 * math.pi  # limited travel
    feed_pose(tr, 0.0, lo - 0.2, 0.0)
    assert tr.active_joints() is not None
    with pytest.raises(UnreachableError):
        tr.platform_state()


def test_drives_need_distinct_node_ids():
    with pytest.raises(ValueError, match='distinct'):
        tracker(**{'drives.crank.node_id': NODE['yaw']})


# ---------------------------------------------------------------------- real traces
def _trace(name: str) -> list[can.Message]:
    return list(can.LogReader(str(TRACES / name)))


def _trajectory(t0: float, span: float, rate_hz: float):
    """TPDO1s of both drives along a smooth motion: (timestamp, order, id, data, truth)."""
    times = t0 + np.arange(0.0, span, 1.0 / rate_hz)
    mid, half = (CRANK_LO + CRANK_HI) / 2, (CRANK_HI - CRANK_LO) / 2 * 0.9
    for k, t in enumerate(times):
        yaw = 2.5 * math.sin(0.31 * (t - t0))
        crank = mid + half * math.sin(1.7 * (t - t0))
        for joint, angle in (('yaw', yaw), ('crank', crank)):
            arbitration_id, data, _ = tpdo(joint, angle, float(t))
            yield float(t), 1, k, arbitration_id, data, (yaw, crank)


@pytest.mark.parametrize('trace', ['ixxat1.log', 'pcan1.log', 'pcan2.log', 'pcan3.log'])
def test_real_canopen_traffic_mixed_with_the_drives_is_ignored(trace):
    """SOURCES.md: CiA 301 I/O networks, no CiA 402 drives. They do use node ids 1 and 2:
    a heartbeat 0x701 (operational) and node-guarding requests 0x702#R. On the wire a
    heartbeat of 'node 1' is one, so it is reported as the yaw drive's NMT state; it can
    never move a joint. Everything else is foreign and ignored; nothing is refused."""
    foreign = _trace(trace)
    t0, span = foreign[0].timestamp, foreign[-1].timestamp - foreign[0].timestamp
    # About 2000 poses over the whole trace (its traffic is the point, not our rate).
    own = list(_trajectory(t0, span, rate_hz=max(2.0, 2000.0 / span)))
    mixed = heapq.merge(
        ((m.timestamp, 0, i, m) for i, m in enumerate(foreign)),
        ((t, order, k, (arb, data, truth)) for t, order, k, arb, data, truth in own),
        key=lambda item: (item[0], item[1], item[2]),
    )
    gap = {'state.max_sample_gap': 2.0}
    tr, clean = tracker(**gap), tracker(**gap)
    kinds = dict.fromkeys(FrameKind, 0)
    poses = 0
    for t, order, _, item in mixed:
        if order == 0:
            kinds[tr.feed_message(item)] += 1
            continue
        arb, data, truth = item
        assert tr.feed(arb, data, t) is FrameKind.TPDO1
        clean.feed(arb, data, t)
        if arb != TPDO1['crank']:
            continue
        # Mixing in the foreign traffic changes nothing, and the truth is recovered.
        assert tr.active_joints() == clean.active_joints()
        if poses % 50 == 0:
            state = tr.platform_state()
            assert state == clean.platform_state()
            check_state_matches_truth(state, *truth)
        poses += 1
    heartbeats_of_node_1 = sum(
        1 for m in foreign if m.arbitration_id == 0x700 + NODE['yaw'] and not m.is_remote_frame
    )
    assert kinds[FrameKind.MALFORMED] == 0
    assert kinds[FrameKind.TPDO1] == 0
    assert kinds[FrameKind.HEARTBEAT] == heartbeats_of_node_1
    assert kinds[FrameKind.IGNORED] == len(foreign) - heartbeats_of_node_1
    assert poses > 1000
    if heartbeats_of_node_1:
        assert tr.drives['yaw'].nmt_state is NmtState.OPERATIONAL


def test_a_foreign_tpdo1_on_a_drive_id_is_counted_not_trusted():
    """The I/O module 0x0F of pcan2 sends 8-byte TPDO1s; re-addressed to node 1 (a
    device with the yaw drive's id on the same bus) they are refused, every one."""
    foreign = [m for m in _trace('pcan2.log') if m.arbitration_id == 0x18F]
    assert foreign and all(len(m.data) == 8 for m in foreign)
    tr = tracker()
    feed_pose(tr, 0.4, 0.1, foreign[0].timestamp - 1.0)
    before = tr.platform_state()
    for m in foreign:
        assert tr.feed(TPDO1['yaw'], m.data, m.timestamp) is FrameKind.MALFORMED
    assert tr.platform_state() == before
    assert tr.drives['yaw'].malformed == len(foreign)
    assert tr.report()['malformed frames'] == str(len(foreign))


def test_traces_are_there():
    assert Path(TRACES / 'SOURCES.md').is_file()


# ---------------------------------------------------------------------- drive cycles
SYNC = 0x080
FOREIGN = [(0x605, bytes(8)), (0x000, b'\x01\x00'), (0x703, b'\x05'), (0x18F, bytes(6))]


@st.composite
def sync_cycles(draw):
    """Cycles of a bus: each a SYNC, then the TPDO1s of the drives that answer it (in
    any order, with foreign frames between), as (joint, counts) lists."""
    cycles = []
    for _ in range(draw(st.integers(1, 25))):
        senders = draw(st.permutations(['yaw', 'crank']))[: draw(st.integers(0, 2))]
        cycles.append([(j, draw(st.integers(-(2**20), 2**20))) for j in senders])
    return cycles


def _expected_cycles(cycles):
    """Reference, cycle by cycle: a cycle in which some drive answered gives one sample
    of both drives' newest counts, complete if both answered; none before both were
    heard."""
    last: dict[str, int] = {}
    expected = []
    for answers in cycles:
        last.update(answers)
        if answers and len(last) == 2:
            expected.append(((last['yaw'], last['crank']), len(answers) == 2))
    return expected


@settings(max_examples=200, deadline=None)
@given(
    cycles=sync_cycles(), foreign=st.lists(st.sampled_from(FOREIGN), max_size=40), data=st.data()
)
def test_every_sync_cycle_is_closed_once_with_its_own_samples(cycles, foreign, data):
    tr = tracker()
    frames = []
    for answers in cycles:
        frames.append((SYNC, b''))
        frames += [(TPDO1[j], encode_tpdo1(OPERATION_ENABLED, c)) for j, c in answers]
    frames.append((SYNC, b''))  # the next cycle's SYNC closes the last one
    for arbitration_id, payload in foreign:  # foreign traffic anywhere in between
        frames.insert(data.draw(st.integers(0, len(frames))), (arbitration_id, payload))
    taken = []
    for k, (arbitration_id, payload) in enumerate(frames):
        tr.feed(arbitration_id, payload, 1.0 + 0.001 * k)
        if data.draw(st.booleans()):  # the reader takes them whenever it likes
            taken += tr.take_cycles()
    taken += tr.take_cycles()
    got = [
        (
            (SCALING['yaw'].to_counts(c.positions[0]), SCALING['crank'].to_counts(c.positions[1])),
            c.complete,
        )
        for c in taken
    ]
    assert got == _expected_cycles(cycles)
    assert tr.cycles_closed == len(taken)
    assert tr.cycles_incomplete == sum(not complete for _, complete in got)
    assert tr.take_cycles() == []


def test_without_sync_a_drives_second_tpdo1_closes_the_cycle():
    tr = tracker()
    feed_pose(tr, 0.1, 0.2, 0.0)
    assert [c.complete for c in tr.take_cycles()] == [True]
    # The crank drive falls silent; the yaw drive goes on sending on its own.
    for k, yaw in enumerate((0.11, 0.12, 0.13)):
        tr.feed(*tpdo('yaw', yaw, 0.01 * (k + 1)))
    cycles = tr.take_cycles()
    assert [c.complete for c in cycles] == [False, False]  # the third is still open
    assert [round(c.positions[0], 6) for c in cycles] == [0.11, 0.12]
    assert all(c.positions[1] == pytest.approx(0.2, abs=1e-6) for c in cycles)
    assert cycles[0].timestamp == 0.01


def test_a_full_cycle_backlog_keeps_the_newest_and_counts_the_rest():
    tr = PlatformStateTracker(
        KIN,
        SCALING,
        NODE,
        PARAMS['limits.head_radius'],
        PARAMS['state.velocity_samples'],
        PARAMS['state.max_sample_gap'],
        cycle_backlog=3,
    )
    for k in range(5):
        feed_pose(tr, 0.01 * k, 0.0, 0.004 * k)
    assert [round(c.positions[0], 6) for c in tr.take_cycles()] == [0.02, 0.03, 0.04]
    assert (tr.cycles_closed, tr.cycles_dropped) == (5, 2)
    with pytest.raises(ValueError, match='cycle_backlog'):
        PlatformStateTracker(tr.kinematics, tr.scalings, NODE, 0.01, 4, 0.5, cycle_backlog=0)


def test_the_backlog_is_state_cycle_backlog():
    # from_parameters once kept 1024 cycles whatever platform.yaml said.
    tr = tracker(**{'state.cycle_backlog': 2})
    for k in range(4):
        feed_pose(tr, 0.01 * k, 0.0, 0.004 * k)
    assert len(tr.take_cycles()) == 2 and tr.cycles_dropped == 2

"""Replay agreement: recorded positions found among the replayed ones, by value."""

import math

import numpy as np
import pytest

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.runs.replay_check import (
    encoder_tolerances,
    joint_state_agreement,
    nearest_distance,
)
from spheroplat_ros.core.runs.run_folder import TABLE_COLUMNS, Table

PARAMS = load_parameters()
COLUMNS = TABLE_COLUMNS['joint_states']


def _table(yaw, crank) -> Table:
    yaw, crank = np.asarray(yaw, float), np.asarray(crank, float)
    rows = np.full((yaw.size, len(COLUMNS)), math.nan)
    rows[:, 0] = np.arange(yaw.size) * 0.02
    rows[:, 1], rows[:, 2] = yaw, crank
    return Table(COLUMNS, rows)


def test_nearest_distance_against_brute_force():
    rng = np.random.default_rng(3)
    values, reference = rng.normal(size=50), rng.normal(size=70)
    brute = np.abs(values[:, None] - reference[None, :]).min(axis=1)
    np.testing.assert_allclose(nearest_distance(values, reference), brute)
    assert np.all(np.isinf(nearest_distance([1.0], [])))


def test_tolerances_come_from_the_encoders():
    tol = encoder_tolerances(PARAMS)
    assert tol['yaw_rad'] == JointScaling.from_parameters(PARAMS, 'yaw').resolution_rad
    assert tol['coupler_rad'] == tol['crank_rad']
    assert encoder_tolerances(PARAMS, counts=2.0)['yaw_rad'] == pytest.approx(2 * tol['yaw_rad'])


def test_a_subsampled_recording_agrees_a_lost_cycle_or_a_shift_does_not():
    res = JointScaling.from_parameters(PARAMS, 'crank').resolution_rad
    counts = np.arange(0, 2000, 7)  # a crank ramp, one value per cycle
    every_cycle = counts * res
    tol = {'crank_rad': res}
    # A recording that sampled every fifth cycle is a subset of a replay of every cycle.
    recorded = _table(np.zeros(every_cycle[::5].size), every_cycle[::5])
    replayed = _table(np.zeros(every_cycle.size), every_cycle)
    good = joint_state_agreement(recorded, replayed, tol)['crank_rad']
    assert good.ok() and good.matched == good.rows == recorded.data.shape[0]
    # A replay that lost one recorded cycle does not reproduce the run.
    lost = _table(np.zeros(every_cycle.size - 1), np.delete(every_cycle, 10))
    one_lost = joint_state_agreement(recorded, lost, tol)['crank_rad']
    assert one_lost.matched == one_lost.rows - 1 and not one_lost.ok()
    # A replay decoded 3.5 counts off is far from every recorded value.
    shifted = _table(np.zeros(every_cycle.size), every_cycle + 3.5 * res)
    bad = joint_state_agreement(recorded, shifted, tol)['crank_rad']
    assert bad.matched == 0 and not bad.ok()
    assert 'crank_rad: 0/' in bad.describe()
    # No recorded rows is no evidence.
    assert not joint_state_agreement(_table([], []), replayed, tol)['crank_rad'].ok()


def test_log_positions_decode_only_the_drives_tpdo1s():
    import can

    from spheroplat_ros.core.can.pdo import encode_tpdo1
    from spheroplat_ros.core.runs.replay_check import log_positions, positions_from_log

    yaw = JointScaling.from_parameters(PARAMS, 'yaw')
    yaw_id = 0x180 + int(PARAMS['drives.yaw.node_id'])
    frames = [
        can.Message(arbitration_id=yaw_id, data=encode_tpdo1(0x1637, 1000), is_extended_id=False),
        can.Message(arbitration_id=yaw_id, data=bytes(8), is_extended_id=False),  # refused
        can.Message(arbitration_id=0x18F, data=encode_tpdo1(0, 5), is_extended_id=False),
        can.Message(arbitration_id=yaw_id, is_remote_frame=True, is_extended_id=False),
    ]
    positions = log_positions(frames, PARAMS)
    assert positions['yaw_rad'].tolist() == [yaw.to_rad(1000)]
    assert positions['crank_rad'].size == 0
    replayed = _table([yaw.to_rad(1000), yaw.to_rad(1001)], [0.0, 0.0])
    check = positions_from_log(
        replayed, {'yaw_rad': positions['yaw_rad']}, encoder_tolerances(PARAMS)
    )['yaw_rad']
    assert check.rows == 2 and check.matched == 1 and not check.ok()

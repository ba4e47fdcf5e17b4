"""bench/bench_chain.py's attribution of missed TPDO1s to CPU stalls, on a log made here.

A bus log of 100 cycles (SYNC every 4 ms, both drives answering 0.5 ms after it) in
which three cycles lack a drive's TPDO1, and a watch (tools/vcpu_stall_watch.py's
output) whose stalls overlap two of those cycles, on two CPUs, one stall crossing the
other: the analysis must find the three misses, put two in stalls, and give the share
of all cycles the stalls overlap.
"""

import can
import numpy as np
import pytest

from conftest import load_bench

PERIOD = 0.004
T0 = 1_800_000_000.0
TPDO = {'yaw': 0x181, 'crank': 0x182}


@pytest.fixture(scope='module')
def bench():
    return load_bench('bench_chain')


def _log(missing: dict[int, str]) -> list[can.Message]:
    frames = []
    for k in range(100):
        sync = T0 + k * PERIOD
        frames.append(can.Message(timestamp=sync, arbitration_id=0x080, is_extended_id=False))
        for joint, frame_id in TPDO.items():
            if missing.get(k) != joint:
                frames.append(
                    can.Message(
                        timestamp=sync + 0.0005, arbitration_id=frame_id, is_extended_id=False
                    )
                )
    return frames


def test_misses_in_a_stall_are_told_from_the_others(bench):
    missing = {20: 'yaw', 50: 'crank', 80: 'yaw'}
    summary, cycles, missed = bench.bus_cycles(_log(missing), TPDO, PERIOD)
    assert summary['tpdo_missed']['total'] == 3
    np.testing.assert_allclose(missed[0], [T0 + k * PERIOD for k in sorted(missing)])
    watched = [
        # cpu0: a 6 ms stall from 1 ms into cycle 20 (overlaps cycles 20 and 21)
        {'cpu': 0, 'policy': 'SCHED_FIFO 99', 'steal_s': 0.01, 'stalls': [[T0 + 0.081, 0.006]]},
        # cpu1: one crossing it, and one inside cycle 80
        {
            'cpu': 1,
            'policy': 'SCHED_FIFO 99',
            'steal_s': 0.02,
            'stalls': [[T0 + 0.085, 0.002], [T0 + 80 * PERIOD + 0.001, 0.003]],
        },
    ]
    result = bench.tpdo_misses_in_stalls(watched, cycles, missed)
    assert result['tpdo_missed'] == 3 and result['tpdo_missed_in_stalls'] == 2
    assert result['stalls'] == 2  # the crossing two are one span
    assert result['stalled_s'] == pytest.approx(0.006 + 0.003, abs=1e-6)  # Unix-time floats
    assert result['steal_s'] == pytest.approx(0.03)
    # cycles 20, 21 and 80 of the 99 counted (from the first SYNC after both drives'
    # first TPDO1, the second) overlap a stall
    assert summary['syncs'] == 99
    assert result['cycles_in_stalls_share'] == pytest.approx(3 / 99)

"""bench/bench_chain.py runs end to end, tiny: a 3 s drive of the process chain, quiet.

The structure of the report only (its rows and their keys, counts that are counts, and
that the analysis found the drive cycles in can.log); no timing and no target is
asserted: that is the benchmark's job, on an idle host, rows side by side in one run.
"""

from conftest import run_bench_tiny

KEYS = {
    'load',
    'folder',
    'bus',
    'faults',
    'recoveries',
    'setpoints',
    'cycles_dropped',
    'syncs',
    'syncs_excluded',
    'tpdo1_frames',
    'tpdo_missed',
    'tracking',
    'sync_abs_jitter_ms',
    'sync_mean_period_ms',
    'latency_ms',
    'can_log_gaps',
    'time_base_offset_s',
    'time_base_matched',
    'fx_correlation',
    'cpu_per_played_s',
    'durations_s',
    'vcpu_stalls',
    'targets',
}


def test_bench_chain_tiny(ros_env, tmp_path):
    report, stdout = run_bench_tiny('bench_chain', ros_env, tmp_path)
    assert report['loads'] == [0]
    (row,) = report['rows']
    assert set(row) == KEYS, set(row) ^ KEYS
    assert row['load'] == 0
    for count in (
        row['faults'],
        row['recoveries'],
        row['cycles_dropped']['total'],
        row['cycles_dropped']['backlog_full'],
        row['cycles_dropped']['incomplete'],
        row['setpoints']['holes'],
        row['setpoints']['missing'],
        *(row['tpdo_missed'][k] for k in ('total', 'yaw', 'crank')),
    ):
        assert isinstance(count, int) and count >= 0, row
    # The analysis found the drives cycling: SYNCs, both drives' TPDO1s, setpoints due.
    assert row['syncs'] > 0 and row['tpdo1_frames'] > 0, row
    assert row['setpoints']['due'] > 0 and row['setpoints']['published'] > 0, row
    assert row['latency_ms']['n'] > 0 and row['sync_abs_jitter_ms']['n'] > 0, row
    assert set(row['tracking']) == {'yaw', 'crank'}, row['tracking']
    assert set(row['fx_correlation']) == {'simulated', 'measured', 'difference'}
    assert {'driver', 'state', 'sim_drive', 'cueing', 'recorder'} <= set(row['cpu_per_played_s'])
    assert all(v >= 0 for v in row['cpu_per_played_s'].values()), row['cpu_per_played_s']
    assert set(row['targets']) == set(report['targets'])
    assert 'TPDO miss' in stdout and 'zero missed TPDOs' in stdout  # table and targets
    assert row['vcpu_stalls'] is None  # no --watch-stalls

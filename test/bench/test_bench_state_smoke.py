"""bench/bench_state.py runs end to end, tiny (no timing is asserted: that is the
benchmark's job, side by side in one run)."""

from conftest import run_bench_tiny

ROWS = [
    'python-can Notifier, counting frames',
    '+ PlatformStateTracker',
    'state node, SingleThreadedExecutor',
    'state node, MultiThreadedExecutor',
    'state node, QueueOnceMultiThreadedExecutor',
]


def test_bench_state_tiny(ros_env, tmp_path):
    report, stdout = run_bench_tiny('bench_state', ros_env, tmp_path)
    assert [row['name'] for row in report['rows']] == ROWS
    for row in report['rows']:
        # Every row took the whole burst: the nodes published every one of its cycles.
        assert row['cycles'] == report['cycles'] == 200, row
        assert row['cpu_us_per_cycle'] > 0.0 and row['cycles_per_s'] > 0.0, row
    assert report['rows'][0]['cpu_vs_reference'] == 1.0
    assert 'x reference' in stdout  # the side-by-side table

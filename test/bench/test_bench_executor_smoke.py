"""bench/bench_executor.py runs end to end, tiny (no timing is asserted: that is the
benchmark's job, side by side in one run)."""

from conftest import run_bench_tiny


def test_bench_executor_tiny(ros_env, tmp_path):
    report, stdout = run_bench_tiny('bench_executor', ros_env, tmp_path)
    assert [row['name'] for row in report['rows']] == [
        'rclpy MultiThreadedExecutor',
        'QueueOnceMultiThreadedExecutor',
    ]
    for row in report['rows']:
        assert row['cycle_ms'] == 20.0, row
        assert row['setpoints_sent'] > 0 and row['cycles_due'] > 0, row
        assert 0 < row['setpoints_received'] <= row['setpoints_sent'], row
        assert row['cpu_cores'] > 0.0, row
    assert '| watchdog trips |' in stdout  # the side-by-side table

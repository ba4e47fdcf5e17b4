"""bench/bench_driver.py runs end to end, tiny (no timing is asserted: that is the
benchmark's job, on an idle host, side by side in one run)."""

from conftest import run_bench_tiny

ROWS = {
    'driver node (MT, Python SYNC)',
    'driver node (MT, periodic SYNC)',
    'control timer, SingleThreadedExecutor',
    'control timer, EventsExecutor',
    'CycleRunner thread (no ROS; setpoint by call)',
    'canopen sync.start + rpdo[1].start (no limiter)',
}


def test_bench_driver_tiny(ros_env, tmp_path):
    report, stdout = run_bench_tiny('bench_driver', ros_env, tmp_path, '--rates', '250')
    assert {row['name'] for row in report['rows']} == ROWS
    for row in report['rows']:
        assert row['rate_hz'] == 250.0
        assert row['sync']['syncs'] > 0, row
        assert 'n' in row['latency_ms'], row
    # Setpoint steps reached the bus. Not asserted per row: on a loaded shared host one
    # row's driver may quick-stop on a late TPDO, which is the safety layer working.
    assert sum(row['latency_ms']['n'] for row in report['rows']) >= 1, report['rows']
    assert 'SYNC mean' in stdout  # the side-by-side table

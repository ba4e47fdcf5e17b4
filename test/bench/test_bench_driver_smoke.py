"""bench/bench_driver.py runs end to end, tiny (no timing is asserted: that is the
benchmark's job, on an idle host, side by side in one run)."""

import json
import subprocess
import sys

from conftest import REPO_ROOT

ROWS = {'driver node (MT, Python SYNC)', 'driver node (MT, periodic SYNC)',
        'control timer, SingleThreadedExecutor', 'control timer, EventsExecutor',
        'CycleRunner thread (no ROS; setpoint by call)',
        'canopen sync.start + rpdo[1].start (no limiter)'}


def test_bench_driver_tiny(ros_env, tmp_path):
    out = tmp_path / 'bench_driver.json'
    proc = subprocess.run(
        [sys.executable, 'bench/bench_driver.py', '--tiny', '--rates', '250', '--out', str(out)],
        check=False, cwd=REPO_ROOT, env=ros_env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stderr, proc.stderr
    report = json.loads(out.read_text())
    assert {row['name'] for row in report['rows']} == ROWS
    for row in report['rows']:
        assert row['rate_hz'] == 250.0
        assert row['sync']['syncs'] > 0, row
        assert 'n' in row['latency_ms'], row
    # Setpoint steps reached the bus. Not asserted per row: on a loaded shared host one
    # row's driver may quick-stop on a late TPDO, which is the safety layer working.
    assert sum(row['latency_ms']['n'] for row in report['rows']) >= 1, report['rows']
    assert 'SYNC mean' in proc.stdout  # the side-by-side table

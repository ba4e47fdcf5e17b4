"""bench/bench_executor.py runs end to end, tiny (no timing is asserted: that is the
benchmark's job, side by side in one run)."""

import json
import subprocess
import sys

from conftest import REPO_ROOT


def test_bench_executor_tiny(ros_env, tmp_path):
    out = tmp_path / 'bench_executor.json'
    proc = subprocess.run([sys.executable, 'bench/bench_executor.py', '--tiny', '--out', str(out)],
                          check=False, cwd=REPO_ROOT, env=ros_env, capture_output=True,
                          text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(out.read_text())
    assert [row['name'] for row in report['rows']] == [
        'rclpy MultiThreadedExecutor', 'QueueOnceMultiThreadedExecutor']
    for row in report['rows']:
        assert row['cycle_ms'] == 20.0, row
        assert row['setpoints_sent'] > 0 and row['cycles_due'] > 0, row
        assert 0 < row['setpoints_received'] <= row['setpoints_sent'], row
        assert row['cpu_cores'] > 0.0, row
    assert '| watchdog trips |' in proc.stdout  # the side-by-side table

"""bench/bench_state.py runs end to end, tiny (no timing is asserted: that is the
benchmark's job, side by side in one run)."""

import json
import subprocess
import sys

from conftest import REPO_ROOT

ROWS = ['python-can Notifier, counting frames', '+ PlatformStateTracker',
        'state node, SingleThreadedExecutor', 'state node, MultiThreadedExecutor',
        'state node, QueueOnceMultiThreadedExecutor']


def test_bench_state_tiny(ros_env, tmp_path):
    out = tmp_path / 'bench_state.json'
    proc = subprocess.run([sys.executable, 'bench/bench_state.py', '--tiny', '--out', str(out)],
                          check=False, cwd=REPO_ROOT, env=ros_env, capture_output=True,
                          text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(out.read_text())
    assert [row['name'] for row in report['rows']] == ROWS
    for row in report['rows']:
        # Every row took the whole burst: the nodes published every one of its cycles.
        assert row['cycles'] == report['cycles'] == 200, row
        assert row['cpu_us_per_cycle'] > 0.0 and row['cycles_per_s'] > 0.0, row
    assert report['rows'][0]['cpu_vs_reference'] == 1.0
    assert 'x reference' in proc.stdout  # the side-by-side table

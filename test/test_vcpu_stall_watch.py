"""tools/vcpu_stall_watch.py finds a stretch in which its CPU ran nothing of its own.

Stopping the watch's processes (SIGSTOP, 0.3 s) is such a stretch, as a hypervisor's
steal is: every CPU's watcher must report one stall of about that length, when it was.
A SIGINT ends the watch before its duration, with the file written.
"""

import json
import os
import signal
import subprocess
import sys
import time

from conftest import REPO_ROOT

STOPPED_S = 0.3


def test_a_stopped_cpu_watcher_reports_the_stall_when_and_as_long_as_it_was(tmp_path):
    out = tmp_path / 'stalls.json'
    proc = subprocess.Popen(
        [
            sys.executable,
            str(REPO_ROOT / 'tools' / 'vcpu_stall_watch.py'),
            '--duration',
            '60',
            '--gap-ms',
            '50',
            '--out',
            str(out),
        ],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: the pool's workers with it
    )
    time.sleep(1.5)  # the workers are in their loops
    stopped_at = time.time()
    os.killpg(proc.pid, signal.SIGSTOP)
    time.sleep(STOPPED_S)
    os.killpg(proc.pid, signal.SIGCONT)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)  # the watch itself, not its workers
    output, _ = proc.communicate(timeout=30)  # well before its 60 s
    assert proc.returncode == 0, output
    results = json.loads(out.read_text())
    assert sorted(r['cpu'] for r in results) == sorted(os.sched_getaffinity(0))
    for result in results:
        assert result['steal_s'] >= 0.0
        long = [(t, length) for t, length in result['stalls'] if length >= STOPPED_S * 0.9]
        assert len(long) == 1, result
        ((last_wake, length),) = long
        assert stopped_at - 0.05 < last_wake + length and last_wake < stopped_at + 0.05
        assert length < STOPPED_S + 1.0
    assert output.count('stalls over 50 ms') == len(results)

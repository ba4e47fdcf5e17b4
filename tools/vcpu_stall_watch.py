#!/usr/bin/env python3
"""Find the moments a CPU was taken from every thread of this machine, and how long.

One process per CPU, pinned to it at SCHED_FIFO 99 (nothing in the guest preempts it
but the kernel's own interrupts), sleeps ``--tick-ms`` in a loop and records each wake
that came more than ``--gap-ms`` after the one before: a stretch in which that CPU ran
nothing of this machine's (on a virtual machine, the hypervisor's steal). Also reports
each CPU's steal time from ``/proc/stat`` over the watch. Run it as root beside the
demo or ``bench/bench_chain.py``; compare its stalls (Unix time, s) with can.log's:

    .venv/bin/python tools/vcpu_stall_watch.py --duration 110 --out stalls.json &
    .venv/bin/python bench/bench_chain.py --load 1 --out bench.md

(``bench_chain.py --watch-stalls`` does this for each row and attributes each missed
TPDO1 to a stall or not.) It stops at ``--duration`` or on SIGINT/SIGTERM, then writes
the JSON. It costs a few per cent of each CPU itself (two wakes a millisecond per CPU).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import time
from pathlib import Path
from typing import Any

#: Field of a ``cpuN`` line of /proc/stat (after the name) holding steal time, in
#: USER_HZ ticks (proc(5)).
STEAL_FIELD = 7


def steal_s(cpu: int) -> float:
    """Steal time of ``cpu`` so far (s), from /proc/stat."""
    ticks_per_s = os.sysconf('SC_CLK_TCK')
    for line in Path('/proc/stat').read_text().splitlines():
        name, *fields = line.split()
        if name == f'cpu{cpu}':
            return int(fields[STEAL_FIELD]) / ticks_per_s
    raise ValueError(f'no cpu{cpu} in /proc/stat')


def watch(
    cpu: int, duration_s: float, tick_s: float, gap_s: float, stop: Any, results: Any
) -> None:
    """Sleep-and-check on ``cpu`` until ``duration_s`` or ``stop``; its stalls to ``results``."""
    os.sched_setaffinity(0, {cpu})
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent says when (``stop``)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
        policy = 'SCHED_FIFO 99'
    except PermissionError:
        policy = 'normal scheduling (not root: stalls include other processes)'
    steal_before = steal_s(cpu)
    stalls: list[tuple[float, float]] = []  # (Unix time of the last wake before, length s)
    last = time.time()
    end = last + duration_s
    while last < end and not stop.is_set():
        time.sleep(tick_s)
        now = time.time()
        if now - last > gap_s:
            stalls.append((last, now - last))
        last = now
    results.put(
        {'cpu': cpu, 'policy': policy, 'steal_s': steal_s(cpu) - steal_before, 'stalls': stalls}
    )


def watch_all(duration_s: float, tick_s: float, gap_s: float, out: Path) -> list[dict[str, Any]]:
    """Watch every CPU this process may run on until ``duration_s`` or SIGINT/SIGTERM."""
    context = multiprocessing.get_context('fork')
    stop, results = context.Event(), context.Queue()
    cpus = sorted(os.sched_getaffinity(0))
    workers = [
        context.Process(target=watch, args=(cpu, duration_s, tick_s, gap_s, stop, results))
        for cpu in cpus
    ]
    for worker in workers:
        worker.start()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    watched = sorted((results.get() for _ in workers), key=lambda r: r['cpu'])
    for worker in workers:
        worker.join()
    out.write_text(json.dumps(watched, indent=1))
    return watched


def main() -> int:
    """Watch every CPU in parallel; write and summarise the stalls."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--duration', type=float, default=60.0, metavar='S', help='or until SIGINT/SIGTERM'
    )
    parser.add_argument('--tick-ms', type=float, default=0.5)
    parser.add_argument('--gap-ms', type=float, default=2.0)
    parser.add_argument('--out', type=Path, required=True, help='JSON file to write')
    args = parser.parse_args()
    for result in watch_all(args.duration, args.tick_ms * 1e-3, args.gap_ms * 1e-3, args.out):
        lengths = [length for _, length in result['stalls']]
        print(
            f'cpu{result["cpu"]} ({result["policy"]}): steal {result["steal_s"]:.2f} s, '
            f'{len(lengths)} stalls over {args.gap_ms:g} ms, longest '
            f'{1e3 * max(lengths, default=0.0):.1f} ms'
        )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

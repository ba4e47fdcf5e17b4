#!/usr/bin/env python3
"""Catch a stalled driver in the act: its stacks at the moment its SYNC stops.

Waits for the driver process (``spheroplat_ros.nodes.driver_node``) to appear, reads
its CAN bus from its command line, and listens there. When no SYNC has come for
``--gap-ms`` while the driver is cycling, it sends the driver ``SIGUSR1``: every node
registers faulthandler on it (``nodes/realtime_log.enable_stack_dump``), which writes
each thread's Python stack to the driver's log from the C signal handler, so the dump
shows what the threads are doing *during* the stall even while one of them holds the
GIL. At most one dump per stall. Run it beside the demo, as root, above the chain:

    chrt -f 70 .venv/bin/python tools/stall_watch.py &
    .venv/bin/spheroplat demo

and read ``runs/demo/logs/driver.log`` (``Current thread`` / ``Thread 0x...`` blocks).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import time
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from spheroplat_ros.core.can.can_bus import bus_arguments
from spheroplat_ros.core.can.canopen_ids import SYNC_COB_ID

DRIVER_MODULE = 'spheroplat_ros.nodes.driver_node'
#: s without SYNC after which the driver is taken to have stopped cycling: the watch ends.
QUIET_END_S = 3.0


def find_driver(timeout_s: float) -> tuple[int, list[str]]:
    """(pid, argv) of the driver process, waiting up to ``timeout_s`` s for it."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for entry in Path('/proc').iterdir():
            if not entry.name.isdigit() or int(entry.name) == os.getpid():
                continue
            try:
                argv = (entry / 'cmdline').read_bytes().decode().split('\0')
            except OSError:
                continue
            if DRIVER_MODULE in argv:
                return int(entry.name), argv
        time.sleep(0.05)
    raise SystemExit(f'stall_watch: no {DRIVER_MODULE} process within {timeout_s} s')


#: /proc/<pid>/task/<tid>/stat fields after the command name (0-based from the state):
#: state, utime, stime (clock ticks), processor, rt_priority, policy.
_STATE, _UTIME, _STIME, _CPU, _RTPRIO, _POLICY = 0, 11, 12, 36, 37, 38
_TICK_S = 1.0 / os.sysconf('SC_CLK_TCK')


def threads() -> dict[int, tuple[str, str, float, int, int]]:
    """Every thread: tid -> (name, state, CPU time s, last CPU, SCHED_FIFO priority or 0)."""
    out = {}
    for task in Path('/proc').glob('[0-9]*/task/[0-9]*/stat'):
        try:
            text = task.read_text()
        except OSError:
            continue
        name = text[text.index('(') + 1 : text.rindex(')')]
        f = text[text.rindex(')') + 2 :].split()
        fifo = int(f[_RTPRIO]) if int(f[_POLICY]) in (1, 2) else 0
        cpu_s = (int(f[_UTIME]) + int(f[_STIME])) * _TICK_S
        out[int(task.parent.name)] = (name, f[_STATE], cpu_s, int(f[_CPU]), fifo)
    return out


def who_ran(before: dict, after: dict, seconds: float, top: int = 8) -> list[str]:
    """The threads that used the most CPU between two :func:`threads` snapshots."""
    used = sorted(((after[t][2] - before[t][2], t) for t in after if t in before), reverse=True)[
        :top
    ]
    return [
        f'{after[t][0]} (tid {t}, FIFO {after[t][4]}, cpu{after[t][3]}): '
        f'{1e3 * d:.0f} ms of {1e3 * seconds:.0f}'
        for d, t in used
        if d > 0
    ]


def bus_of(argv: list[str]) -> tuple[str, str]:
    """(interface, channel) from the driver's ``-p can.interface:=...`` overrides."""
    found = dict(re.findall(r'^can\.(interface|channel):=(.*)$', '\n'.join(argv), re.M))
    return found.get('interface', 'socketcan'), found.get('channel', 'vcan0')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--gap-ms', type=float, default=60.0, help='SYNC gap that dumps')
    parser.add_argument('--wait-s', type=float, default=300.0, help='wait for the driver')
    parser.add_argument('--pid', type=int, help='the driver process (default: found)')
    args = parser.parse_args()
    if args.pid is None:
        pid, argv = find_driver(args.wait_s)
    else:
        pid, argv = args.pid, Path(f'/proc/{args.pid}/cmdline').read_text().split('\0')
    interface, channel = bus_of(argv)
    bus = can.Bus(**bus_arguments(interface, channel))
    print(f'stall_watch: driver pid {pid} on {interface} {channel}', flush=True)
    last_sync: float | None = None
    dumped, dumped_at, at_dump = False, 0.0, {}
    try:
        while True:
            msg = bus.recv(timeout=0.005)
            now = time.monotonic()
            if msg is not None and msg.arbitration_id == SYNC_COB_ID:
                if dumped:
                    print(
                        f'stall_watch: SYNC again after {now - last_sync:.3f} s '
                        f'(at {time.time():.3f}, Unix time); the CPU meanwhile went to:',
                        flush=True,
                    )
                    for line in who_ran(at_dump, threads(), now - dumped_at):
                        print(f'  {line}', flush=True)
                last_sync, dumped = now, False
            elif last_sync is not None and now - last_sync > QUIET_END_S:
                print(f'stall_watch: no SYNC for {QUIET_END_S} s: the driver stopped', flush=True)
                return 0
            elif last_sync is not None and not dumped and now - last_sync > args.gap_ms / 1e3:
                try:
                    os.kill(pid, signal.SIGUSR1)
                except ProcessLookupError:
                    return 0
                dumped, dumped_at, at_dump = True, now, threads()
                running = [
                    f'{name} (FIFO {fifo}, cpu{cpu})'
                    for name, state, _, cpu, fifo in at_dump.values()
                    if state == 'R'
                ]
                print(
                    f'stall_watch: no SYNC for {now - last_sync:.3f} s: dumped; '
                    f'runnable now: {", ".join(running)}',
                    flush=True,
                )
    except KeyboardInterrupt:
        return 0
    finally:
        bus.shutdown()


if __name__ == '__main__':
    sys.exit(main())

"""Chain benchmark: the demo's process chain on the 60 s drive, quiet and beside busy loops.

Each row runs ``spheroplat demo`` (sim_drive, state, driver, cueing and the recorder as
processes of their own, real-time threads where the OS permits; ``--bus auto``: vcan0
where it opens, else python-can's udp_multicast on loopback) on the built-in drive, with
``N`` busy-loop processes (``python3 -c 'while True: pass'``) started before the demo and
killed after it (``--load 0 1``: one quiet row, one beside a busy loop). Its run folder
(kept under ``--runs``) is then read by :func:`analyse_run` alone:

* ``faults`` / ``recoveries``: run.json's ``extra.driver_faults`` (latched at the end)
  and ``extra.driver_recoveries`` (one per driver/recover the demo called);
* ``setpoints``: setpoint.csv rows stamped within the drive (from the first vehicle
  sample's stamp, the drive's start, for ``durations_s.drive`` s) against the
  ``cueing.output_rate`` grid of that window (``due``); ``holes``: consecutive stamps
  that are not one period apart (off by more than 1 % of it), ``missing``: the grid
  points those holes skip;
* ``cycles dropped``: the state node's ``cycles dropped (backlog full)`` plus its
  ``incomplete cycles`` (a cycle closed with one drive's TPDO1 absent);
* ``TPDO missed``: from can.log, while the drives are cycling (from the first SYNC
  after both drives' first TPDO1 to the last SYNC), the SYNCs after which a drive sent
  no TPDO1 before the next SYNC (the last SYNC: before the log ends), per drive, summed;
  ``in_short_cycles`` says how many of them fell in a cycle under half a period long (a
  late SYNC, the next one on time: the drive's answer came after the second). can.log
  is the recorder's socket: a frame it lost outside a lost span (below) counts too;
* ``tracking``: evaluation.json's RMS and max |measured - setpoint| per joint (deg);
* ``SYNC |jitter|``: p50 and p99 of |SYNC period - can.cycle_period| (ms) over the same
  cycling window, from can.log's timestamps (the recorder socket's receive times);
* ``latency``: for every setpoint of the drive window, the time (ms) from its stamp to
  the first RPDO1 frame (yaw or crank) in can.log after it. The driver sends RPDO1s on
  its own cycle, so this is the wait for the driver's next cycle plus the bus's
  transport as the recorder saw it: it does not say that this RPDO1 carries the
  setpoint, nor how long its effect takes (DDS delivery to the driver, its limiter, the
  drives' following). The cueing stamps a setpoint with its grid time, up to half a
  period before it publishes it. Its timer and the driver's both run at 250 Hz, each
  on a phase of its own that every run draws anew, so the wait is mostly that phase
  difference: p50 differs between rows by chance (anywhere within a cycle); the spread
  (p99 - p50) and the tail are what compare. The CSVs' time base is found from the data
  (each joint_states stamp is its cycle's newest TPDO1's bus time, so one offset matches
  them all to can.log); ``time_base_offset_s`` says how far it lies from run.json's
  ``start_time_unix_s``;
* ``f_x correlation``: evaluation.json's ``measured_cueing`` against its ``cueing``
  (simulated) for ``specific_force_x``, and measured minus simulated;
* ``CPU``: each process's CPU time at its stop (``extra.processes.cpu_s``, start-up
  included) per second of played drive (``durations_s.played``);
* ``can_log_gaps``: silences of can.log over 3 cycles between its first and last SYNC:
  ``lost`` where joint_states (the state node's own socket) has cycles inside them, so
  the recorder's socket lost those frames, else ``quiet`` (no cycle in joint_states
  either: the bus was quiet, a stall of the chain, or both sockets lost them). SYNC
  periods, cycles (``syncs_excluded``) and setpoints' waits (``latency_ms.excluded``)
  that overlap a lost span are left out of the figures above: the log says nothing of
  the chain there;
* ``vcpu_stalls`` (``--watch-stalls``; else None): tools/vcpu_stall_watch.py ran beside
  the row (SCHED_FIFO 99, one process per CPU) and its stalls (stretches in which a CPU
  ran nothing of this machine's: a hypervisor's steal) are in the run folder
  (``vcpu_stalls.json``): how many, how long, ``/proc/stat``'s steal, how many missed
  TPDO1s fell in a cycle a stall overlapped (``tpdo_missed_in_stalls``), and the share
  of all cycles one overlapped (``cycles_in_stalls_share``: what chance would give).

The issue's targets are printed under the table, met or missed per row; they are
reported, never a reason to exit non-zero (a demo that fails to run is). Timing of
Python processes on a shared host: compare the rows of one run, not runs.

    .venv/bin/python bench/bench_chain.py                  # quiet and --load 1, 60 s each
    .venv/bin/python bench/bench_chain.py --load 0 1 2 --duration 20
    .venv/bin/python bench/bench_chain.py --tiny           # a 3 s smoke run (the test suite's)
    .venv/bin/python bench/bench_chain.py --watch-stalls   # as root: misses vs. CPU stalls
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from spheroplat_ros.core.can.can_log import read_can_log  # noqa: E402
from spheroplat_ros.core.config import use_loopback_dds  # noqa: E402
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS  # noqa: E402
from spheroplat_ros.core.runs.run_folder import RunFolder  # noqa: E402

SYNC_ID = 0x080
CHANNEL = 'specific_force_x'
HOLE_TOLERANCE = 0.01  # of a period: a stamp step further off one period is a hole
GAP_CYCLES = 3  # cycles without a frame in can.log: a silence (see log_silences)
MATCH_S = 20e-6  # s: a joint_states stamp within this of a TPDO1 in can.log is its frame
BUSY_LOOP = 'while True: pass'
#: The issue's targets: (name, test of a row).
TARGETS: tuple[tuple[str, Any], ...] = (
    (
        'zero faults (none latched, none recovered)',
        lambda r: r['faults'] == 0 and r['recoveries'] == 0,
    ),
    ('zero dropped cycles', lambda r: r['cycles_dropped']['total'] == 0),
    ('zero missed TPDOs', lambda r: r['tpdo_missed']['total'] == 0),
    (
        'tracking RMS <= 0.1 deg, both joints',
        lambda r: all(
            r['tracking'][j]['rms_deg'] is not None and r['tracking'][j]['rms_deg'] <= 0.1
            for j in ACTIVE_JOINTS
        ),
    ),
    (
        'f_x correlation within 0.02 of simulated',
        lambda r: (
            r['fx_correlation']['difference'] is not None
            and abs(r['fx_correlation']['difference']) <= 0.02
        ),
    ),
)


# ---------------------------------------------------------------------- the analysis
def _percentiles(values: Any, scale: float = 1.0) -> dict[str, float | None]:
    values = np.asarray(values, dtype=float) * scale
    if values.size == 0:
        return {'n': 0, 'p50': None, 'p99': None, 'max': None}
    p50, p99 = np.percentile(values, [50, 99])
    return {
        'n': int(values.size),
        'p50': float(p50),
        'p99': float(p99),
        'max': float(values.max()),
    }


Intervals = tuple[np.ndarray, np.ndarray]  # (starts, ends) of disjoint spans, Unix s
NO_SPANS: Intervals = (np.empty(0), np.empty(0))


def overlapping(starts: Any, ends: Any, spans: Intervals) -> np.ndarray:
    """For each [start, end], whether one of ``spans`` (sorted, disjoint) overlaps it."""
    starts, ends = np.asarray(starts, dtype=float), np.asarray(ends, dtype=float)
    span_starts, span_ends = spans
    index = np.searchsorted(span_ends, starts, side='right')  # first span ending after it
    inside = index < span_starts.size
    hit = np.zeros(starts.shape, dtype=bool)
    hit[inside] = span_starts[index[inside]] < ends[inside]
    return hit


def log_silences(
    frame_times_unix_s: Any, sync_times_unix_s: Any, joint_stamps_unix_s: Any, period_s: float
) -> tuple[Intervals, dict[str, Any]]:
    """Silences of can.log between its first and last SYNC: the recorder's, or the bus's.

    A silence is over ``GAP_CYCLES`` cycles without a logged frame. The state node has a
    socket of its own: where joint_states has cycles stamped inside a silence, the bus
    was busy and the recorder's socket lost the frames (``lost``); else the bus was quiet
    (``quiet``: the chain stalled). Returns the lost spans and a summary.
    """
    out: dict[str, Any] = {'lost': 0, 'lost_s': 0.0, 'lost_cycles': 0, 'quiet': 0, 'quiet_s': 0.0}
    syncs = np.asarray(sync_times_unix_s, dtype=float)
    if syncs.size == 0:
        return NO_SPANS, out
    times = np.sort(np.asarray(frame_times_unix_s, dtype=float))
    times = times[(times >= syncs.min()) & (times <= syncs.max())]
    joints = np.sort(np.asarray(joint_stamps_unix_s, dtype=float))
    lost: list[tuple[float, float]] = []
    for index in np.flatnonzero(np.diff(times) > GAP_CYCLES * period_s):
        start, end = float(times[index]), float(times[index + 1])
        inside = int(np.count_nonzero((joints > start + MATCH_S) & (joints < end - MATCH_S)))
        kind = 'lost' if inside else 'quiet'
        out[kind] += 1
        out[f'{kind}_s'] += end - start
        out['lost_cycles'] += inside
        if inside:
            lost.append((start, end))
    spans = (np.array([a for a, _ in lost]), np.array([b for _, b in lost]))
    return spans, out


def bus_cycles(
    messages: list[Any], tpdo_ids: dict[str, int], period_s: float, lost: Intervals = NO_SPANS
) -> tuple[dict[str, Any], Intervals, Intervals]:
    """SYNCs, missed TPDO1s and SYNC jitter of a log (frames in the order logged).

    The window opens at the first SYNC after every drive's first TPDO1 and closes at the
    last SYNC; a SYNC whose cycle (up to the next SYNC, the last one's up to the log's
    end) holds no TPDO1 of a drive is a miss of that drive. Cycles and periods that
    overlap a span the recorder ``lost`` are left out (``syncs_excluded``). Returns the
    summary, then the counted cycles and the missed ones (one per drive that missed),
    as (SYNC, next SYNC) spans, Unix s.
    """
    by_id = {frame_id: joint for joint, frame_id in tpdo_ids.items()}
    heard: set[str] = set()
    syncs: list[float] = []
    answers: list[set[str]] = []  # per SYNC of the window: the drives that answered it
    tpdos = 0
    for message in messages:
        frame_id = message.arbitration_id
        if frame_id == SYNC_ID and (syncs or heard == set(tpdo_ids)):
            syncs.append(float(message.timestamp))
            answers.append(set())
        elif frame_id in by_id:
            heard.add(by_id[frame_id])
            if syncs:
                answers[-1].add(by_id[frame_id])
                tpdos += 1
    starts = np.asarray(syncs)
    ends = np.append(starts[1:], np.inf)
    counted = ~overlapping(starts, ends, lost)
    missed = dict.fromkeys(tpdo_ids, 0)
    short = 0  # misses in a cycle under half a period long (a late SYNC, then one on time)
    missed_cycles: list[int] = []
    for k in np.flatnonzero(counted):
        misses = [joint for joint in tpdo_ids if joint not in answers[k]]
        for joint in misses:
            missed[joint] += 1
            missed_cycles.append(int(k))
        short += len(misses) * bool(ends[k] - starts[k] < period_s / 2)
    periods = (ends - starts)[:-1][counted[:-1]]
    summary = {
        'syncs': len(syncs),
        'syncs_excluded': int(np.count_nonzero(~counted)),
        'tpdo1_frames': tpdos,
        'tpdo_missed': {'total': sum(missed.values()), **missed, 'in_short_cycles': short},
        'sync_abs_jitter_ms': _percentiles(np.abs(periods - period_s), 1e3),
        'sync_mean_period_ms': float(1e3 * periods.mean()) if periods.size else None,
    }
    finite = np.minimum(ends, starts + 2.0 * period_s)  # the last cycle: up to the log's end
    return (
        summary,
        (starts[counted], finite[counted]),
        (starts[missed_cycles], finite[missed_cycles]),
    )


#: In a run folder of ``--watch-stalls``: tools/vcpu_stall_watch.py's output over the demo.
STALLS_FILE = 'vcpu_stalls.json'


def stall_spans(watched: list[dict[str, Any]]) -> Intervals:
    """The union of every CPU's stalls in tools/vcpu_stall_watch.py's output (Unix s).

    >>> stall_spans([{'stalls': [[10.0, 0.004]]}, {'stalls': [[10.002, 0.004], [20.0, 0.01]]}])
    (array([10., 20.]), array([10.006, 20.01 ]))
    """
    spans = sorted(
        (float(t), float(t) + float(length)) for w in watched for t, length in w['stalls']
    )
    merged: list[list[float]] = []
    for start, end in spans:
        if merged and start <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    return np.array([a for a, _ in merged]), np.array([b for _, b in merged])


def tpdo_misses_in_stalls(
    watched: list[dict[str, Any]], cycles: Intervals, missed: Intervals
) -> dict[str, Any]:
    """How many missed TPDO1s fell in a cycle that a CPU stall overlapped.

    ``cycles_in_stalls_share``, the share of all counted cycles a stall overlaps, is what
    chance alone would give: misses in stalls well above it are the machine's.
    """
    spans = stall_spans(watched)
    in_stalls = overlapping(*missed, spans)
    every = overlapping(*cycles, spans)
    return {
        'policy': sorted({str(w.get('policy', '')) for w in watched}),
        'stalls': int(spans[0].size),
        'stalled_s': float(np.sum(spans[1] - spans[0])),
        'steal_s': float(sum(float(w.get('steal_s', 0.0)) for w in watched)),
        'tpdo_missed': int(in_stalls.size),
        'tpdo_missed_in_stalls': int(np.count_nonzero(in_stalls)),
        'cycles_in_stalls_share': float(every.mean()) if every.size else None,
    }


def csv_time_base(
    joint_stamps_s: Any, tpdo_times_unix_s: Any, start_time_unix_s: float
) -> tuple[float, float]:
    """The Unix time (s) the CSVs' ``time_s`` counts from, and the share of rows it matches.

    Every joint_states row is stamped with its cycle's newest TPDO1's bus time, so one
    offset puts (nearly) every stamp on a TPDO1 of can.log: the most common difference
    between a few hundred stamps and every TPDO1, refined on the stamps it matches.
    Falls back to run.json's ``start_time_unix_s`` (share 0) when nothing matches.
    """
    stamps = np.asarray(joint_stamps_s, dtype=float)
    tpdos = np.sort(np.asarray(tpdo_times_unix_s, dtype=float))
    if stamps.size == 0 or tpdos.size == 0:
        return start_time_unix_s, 0.0
    sample = stamps[np.linspace(0, stamps.size - 1, min(200, stamps.size)).astype(int)]
    differences = []
    for stamp in sample:  # the TPDO1s within 60 s of the manifest's guess of this stamp
        lo, hi = np.searchsorted(
            tpdos, [start_time_unix_s + stamp - 60.0, start_time_unix_s + stamp + 60.0]
        )
        differences.append(tpdos[lo:hi] - stamp)
    bins, counts = np.unique(np.round(np.concatenate(differences) / MATCH_S), return_counts=True)
    if bins.size == 0:
        return start_time_unix_s, 0.0
    base = float(bins[np.argmax(counts)]) * MATCH_S
    index = np.clip(np.searchsorted(tpdos, base + stamps), 1, tpdos.size - 1)
    nearest = np.where(
        np.abs(tpdos[index] - base - stamps) < np.abs(tpdos[index - 1] - base - stamps),
        index,
        index - 1,
    )
    residual = tpdos[nearest] - base - stamps
    matched = np.abs(residual) < MATCH_S
    if not matched.any():
        return start_time_unix_s, 0.0
    return base + float(np.median(residual[matched])), float(matched.mean())


def setpoint_counts(
    stamps_s: Any, start_s: float, end_s: float, period_s: float
) -> dict[str, Any]:
    """Setpoints stamped in [start_s, end_s) against the grid due, and holes in their stamps."""
    stamps = np.asarray(stamps_s, dtype=float)
    inside = stamps[(stamps >= start_s) & (stamps < end_s)]
    steps = np.diff(inside) / period_s
    holes = np.abs(steps - 1.0) > HOLE_TOLERANCE
    return {
        'published': int(inside.size),
        'due': round((end_s - start_s) / period_s),
        'window_s': end_s - start_s,
        'holes': int(holes.sum()),
        'missing': int(np.maximum(np.round(steps[holes]) - 1, 0).sum()),
    }


def rpdo_latency_ms(
    setpoints_unix_s: Any, rpdo_times_unix_s: Any, lost: Intervals = NO_SPANS
) -> dict[str, Any]:
    """Per setpoint stamp, the time (ms) to the first RPDO1 after it (percentiles).

    A setpoint whose wait overlaps a span the recorder ``lost`` is left out (``excluded``).
    """
    rpdos = np.sort(np.asarray(rpdo_times_unix_s, dtype=float))
    stamps = np.asarray(setpoints_unix_s, dtype=float)
    index = np.searchsorted(rpdos, stamps, side='right')
    stamps, following = stamps[index < rpdos.size], rpdos[index[index < rpdos.size]]
    keep = ~overlapping(stamps, following, lost)
    return {
        **_percentiles(following[keep] - stamps[keep], 1e3),
        'excluded': int(np.count_nonzero(~keep)),
    }


def analyse_run(path: str | Path) -> dict[str, Any]:
    """Read one demo run folder (run.json, params.yaml, can.log, CSVs, evaluation.json).

    Returns the row of the table (see the module's docstring for each entry): counts,
    tracking (deg), SYNC jitter and latency (ms), the f_x correlations and CPU (s/s).
    """
    folder = RunFolder(path, create=False)
    manifest = folder.read_manifest()
    params = folder.read_parameters()
    scores = folder.read_evaluation()
    extra = manifest.extra
    period_s = float(params['can.cycle_period'])
    setpoint_period_s = 1.0 / float(params['cueing.output_rate'])
    node_ids = {joint: int(params[f'drives.{joint}.node_id']) for joint in ACTIVE_JOINTS}
    tpdo_ids = {joint: 0x180 + node_id for joint, node_id in node_ids.items()}
    rpdo_ids = {0x200 + node_id for node_id in node_ids.values()}

    messages = read_can_log(folder.can_log)
    tpdo_times = [m.timestamp for m in messages if m.arbitration_id in tpdo_ids.values()]
    rpdo_times = [m.timestamp for m in messages if m.arbitration_id in rpdo_ids]
    tables = folder.read_tables()
    base, matched = csv_time_base(
        tables['joint_states']['time_s'], tpdo_times, manifest.start_time_unix_s
    )
    lost, silences = log_silences(
        [m.timestamp for m in messages],
        [m.timestamp for m in messages if m.arbitration_id == SYNC_ID],
        base + tables['joint_states']['time_s'],
        period_s,
    )
    cycles, cycle_spans, missed_spans = bus_cycles(messages, tpdo_ids, period_s, lost)
    stalls_file = folder.file(STALLS_FILE)
    stalls = (
        tpdo_misses_in_stalls(json.loads(stalls_file.read_text()), cycle_spans, missed_spans)
        if stalls_file.is_file()
        else None
    )
    vehicle = tables['vehicle']['time_s']
    drive_start = float(vehicle[0]) if len(vehicle) else math.nan
    drive_end = drive_start + float(manifest.durations_s.get('drive', math.nan))
    setpoints = tables['setpoint']['time_s']
    in_drive = setpoints[(setpoints >= drive_start) & (setpoints < drive_end)]

    state = extra.get('state_node', {})
    backlog = int(state.get('cycles dropped (backlog full)', 0))
    incomplete = int(state.get('incomplete cycles', 0))
    tracking = scores.get('tracking') or {}
    simulated = (scores.get('cueing') or {}).get('channels', {}).get(CHANNEL, {})
    measured = (scores.get('measured_cueing') or {}).get('channels', {}).get(CHANNEL, {})
    r_sim, r_meas = simulated.get('correlation'), measured.get('correlation')
    played = float(manifest.durations_s.get('played', math.nan))
    cpu = (extra.get('processes') or {}).get('cpu_s', {})
    return {
        'bus': manifest.bus.kind if manifest.bus else None,
        'faults': len(extra.get('driver_faults', [])),
        'recoveries': len(extra.get('driver_recoveries', [])),
        'setpoints': setpoint_counts(setpoints, drive_start, drive_end, setpoint_period_s),
        'cycles_dropped': {
            'total': backlog + incomplete,
            'backlog_full': backlog,
            'incomplete': incomplete,
            'cycles': int(state.get('cycles', 0)),
        },
        'syncs': cycles['syncs'],
        'syncs_excluded': cycles['syncs_excluded'],
        'tpdo1_frames': cycles['tpdo1_frames'],
        'tpdo_missed': cycles['tpdo_missed'],
        'tracking': {
            j: {
                'rms_deg': (tracking.get(j) or {}).get('rms_deg'),
                'max_deg': (tracking.get(j) or {}).get('max_abs_deg'),
            }
            for j in ACTIVE_JOINTS
        },
        'sync_abs_jitter_ms': cycles['sync_abs_jitter_ms'],
        'sync_mean_period_ms': cycles['sync_mean_period_ms'],
        'latency_ms': rpdo_latency_ms(base + in_drive, rpdo_times, lost),
        'can_log_gaps': silences,
        'time_base_offset_s': base - manifest.start_time_unix_s,
        'time_base_matched': matched,
        'fx_correlation': {
            'simulated': r_sim,
            'measured': r_meas,
            'difference': None if r_sim is None or r_meas is None else r_meas - r_sim,
        },
        'cpu_per_played_s': {name: s / played for name, s in cpu.items()},
        'durations_s': dict(manifest.durations_s),
        'vcpu_stalls': stalls,
    }


# ---------------------------------------------------------------------- the runs
@contextmanager
def busy_loops(count: int) -> Iterator[list[subprocess.Popen]]:
    """``count`` processes spinning a Python busy loop, killed on leaving."""
    procs = [subprocess.Popen([sys.executable, '-c', BUSY_LOOP]) for _ in range(count)]
    try:
        yield procs
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()


@contextmanager
def stall_watch(out: Path | None, guard_s: float) -> Iterator[None]:
    """tools/vcpu_stall_watch.py over the block, its stalls written to ``out`` (None: no watch)."""
    if out is None:
        yield
        return
    watch = subprocess.Popen(
        [
            sys.executable,
            str(REPO / 'tools' / 'vcpu_stall_watch.py'),
            '--duration',
            f'{guard_s:g}',
            '--out',
            str(out),
        ],
        stdout=subprocess.DEVNULL,
    )
    try:
        yield
    finally:
        watch.send_signal(signal.SIGINT)  # it writes its file and ends
        watch.wait(timeout=60)


def run_demo(
    folder: Path,
    load: int,
    duration: float | None,
    bus: str,
    env: dict[str, str],
    watch_stalls: bool = False,
) -> tuple[int, str]:
    """Run ``spheroplat demo`` into ``folder`` beside ``load`` busy loops; (exit code, output).

    ``watch_stalls``: tools/vcpu_stall_watch.py beside it, its output put in the run
    folder as :data:`STALLS_FILE`.
    """
    command = [
        sys.executable,
        '-m',
        'spheroplat_ros.cli.main',
        'demo',
        '--bus',
        bus,
        '--no-animation',
        '--out',
        str(folder),
    ]
    if duration is not None:
        command += ['--duration', f'{duration:g}']
    guard_s = 3 * (duration or 60.0) + 300.0  # against a hang, not a timing requirement
    stalls = folder.with_name(folder.name + '_' + STALLS_FILE) if watch_stalls else None
    with stall_watch(stalls, guard_s), busy_loops(load):
        proc = subprocess.run(
            command,
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            check=False,
            timeout=guard_s,
        )
    if stalls is not None and stalls.is_file() and folder.is_dir():
        stalls.replace(folder / STALLS_FILE)
    return proc.returncode, proc.stdout + proc.stderr


def targets(row: dict[str, Any]) -> dict[str, bool]:
    """Each of the issue's targets: met by this row or not."""
    return {name: bool(test(row)) for name, test in TARGETS}


# ---------------------------------------------------------------------- the report
def _f(value: float | None, spec: str) -> str:
    return 'n/a' if value is None or not math.isfinite(value) else format(value, spec)


def table(rows: list[dict[str, Any]]) -> str:
    """The printed table: one line per load, then the targets, met or missed."""
    done = [r for r in rows if 'error' not in r]
    names = sorted({name for r in done for name in r['cpu_per_played_s']})
    head = (
        f'{"load":>4} {"faults":>6} {"recov":>5} {"setpoints":>11} {"holes":>5} '
        f'{"dropped":>7} {"TPDO miss":>9} {"yaw rms/max":>13} {"crank rms/max":>13} '
        f'{"SYNC|j| p50/p99":>15} {"lat p50/p99":>11} {"f_x r meas/sim":>14} '
        f'{"diff":>6} ' + ' '.join(f'{n[:9]:>9}' for n in names)
    )
    lines = [head, '-' * len(head)]
    for r in rows:
        if 'error' in r:
            lines.append(f'{r["load"]:>4} demo failed: {r["error"]}')
            continue
        s, t, j, lat, fx = (
            r['setpoints'],
            r['tracking'],
            r['sync_abs_jitter_ms'],
            r['latency_ms'],
            r['fx_correlation'],
        )
        lines.append(
            f'{r["load"]:>4} {r["faults"]:>6} {r["recoveries"]:>5} '
            f'{s["published"]:>5}/{s["due"]:<5} {s["holes"]:>5} '
            f'{r["cycles_dropped"]["total"]:>7} {r["tpdo_missed"]["total"]:>9} '
            + ' '.join(
                f'{_f(t[k]["rms_deg"], ".3f"):>6}/{_f(t[k]["max_deg"], ".3f"):<6}'
                for k in ACTIVE_JOINTS
            )
            + f' {_f(j["p50"], ".3f"):>7}/{_f(j["p99"], ".3f"):<7} '
            f'{_f(lat["p50"], ".2f"):>5}/{_f(lat["p99"], ".2f"):<5} '
            f'{_f(fx["measured"], ".3f"):>6}/{_f(fx["simulated"], ".3f"):<7} '
            f'{_f(fx["difference"], "+.3f"):>6} '
            + ' '.join(f'{_f(r["cpu_per_played_s"].get(n), ".3f"):>9}' for n in names)
        )
    lines.append(
        '(setpoints: published/due in the drive window; dropped: backlog full + '
        'incomplete cycles; tracking: deg; SYNC |period - cycle| and setpoint -> '
        'next RPDO1: ms; CPU: s per s of played drive, per process)'
    )
    lost = ', '.join(
        f'load {r["load"]}: {g["lost"]} ({g["lost_s"]:.2f} s, {g["lost_cycles"]} cycles)'
        for r in done
        for g in [r['can_log_gaps']]
    )
    quiet = ', '.join(
        f'load {r["load"]}: {g["quiet"]} ({g["quiet_s"]:.2f} s)'
        for r in done
        for g in [r['can_log_gaps']]
    )
    lines.append(
        f'(can.log silences with cycles in joint_states, frames the recorder lost, '
        f'left out of SYNC, TPDO and latency figures: {lost}; silences of the bus: '
        f'{quiet})'
    )
    watched = [r for r in done if r.get('vcpu_stalls')]
    if watched:
        lines.append(
            '(TPDO1s missed in a cycle a CPU stall overlapped (tools/vcpu_stall_watch.py), '
            'against the share of all cycles one overlapped: '
            + ', '.join(
                f'load {r["load"]}: {w["tpdo_missed_in_stalls"]} of {w["tpdo_missed"]} '
                f'({100 * (w["cycles_in_stalls_share"] or 0.0):.1f} % of cycles; '
                f'{w["stalls"]} stalls, {w["stalled_s"]:.2f} s; steal {w["steal_s"]:.2f} s)'
                for r in watched
                for w in [r['vcpu_stalls']]
            )
            + ')'
        )
    lines.append('')
    lines.append(f'{"target":<46} ' + ' '.join(f'{"load " + str(r["load"]):>8}' for r in done))
    for name, _test in TARGETS:
        lines.append(
            f'{name:<46} '
            + ' '.join(f'{"met" if r["targets"][name] else "MISSED":>8}' for r in done)
        )
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--load',
        type=int,
        nargs='+',
        default=[0, 1],
        metavar='N',
        help='busy-loop processes beside the demo, one row each (default 0 1)',
    )
    parser.add_argument(
        '--duration',
        type=float,
        default=None,
        metavar='S',
        help='play only the first S s of the drive (default: all 60 s)',
    )
    parser.add_argument(
        '--bus',
        choices=('auto', 'vcan0', 'udp'),
        default='auto',
        help="the demo's --bus (default auto: vcan0 where it opens, else udp)",
    )
    parser.add_argument('--tiny', action='store_true', help='a 3 s drive, load 0 (smoke test)')
    parser.add_argument(
        '--watch-stalls',
        action='store_true',
        help='run tools/vcpu_stall_watch.py beside each row (as root: SCHED_FIFO 99) and '
        'say how many missed TPDO1s fell in a CPU stall',
    )
    parser.add_argument('--out', type=Path, default=REPO / 'build' / 'bench' / 'bench_chain.json')
    parser.add_argument(
        '--runs',
        type=Path,
        default=None,
        help='where the run folders go (default: beside --out, <out>_runs/load<N>)',
    )
    args = parser.parse_args(argv)
    if args.tiny:
        args.duration, args.load = 3.0, [0]
    runs = args.runs or args.out.with_name(args.out.stem + '_runs')
    env = use_loopback_dds(dict(os.environ))
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 80))  # as tools/env.sh does
    env['PYTHONUNBUFFERED'] = '1'
    runs.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for load in args.load:
        folder = runs / f'load{load}'
        if folder.joinpath('run.json').is_file():
            shutil.rmtree(folder)  # an earlier run of this bench: none of it may be read
        print(f'load {load}: spheroplat demo into {folder} ...', file=sys.stderr, flush=True)
        code, output = run_demo(folder, load, args.duration, args.bus, env, args.watch_stalls)
        (runs / f'load{load}.out').write_text(output)
        if code != 0 or not folder.joinpath('evaluation.json').is_file():
            rows.append(
                {
                    'load': load,
                    'folder': str(folder),
                    'error': f'exit {code}: {output.strip().splitlines()[-1:]}',
                }
            )
            continue
        row = {'load': load, 'folder': str(folder), **analyse_run(folder)}
        row['targets'] = targets(row)
        rows.append(row)
    print(table(rows))
    drive = rows[0].get('durations_s', {}).get('drive') if rows else None
    print(
        f'({_f(drive, ".1f")} s drive per row, bus {rows[0].get("bus") if rows else "?"}, '
        f'{os.cpu_count()} CPUs; CSV time base - run.json start_time_unix_s: '
        + ', '.join(f'{_f(r.get("time_base_offset_s"), "+.3f")} s' for r in rows)
        + ')'
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                'host': os.uname().nodename,
                'cpus': os.cpu_count(),
                'load_avg': os.getloadavg(),
                'duration_s': args.duration,
                'loads': args.load,
                'busy_loop': BUSY_LOOP,
                'targets': [name for name, _ in TARGETS],
                'rows': rows,
            },
            indent=2,
        )
    )
    print(f'wrote {args.out}')
    return 1 if any('error' in r for r in rows) else 0


if __name__ == '__main__':
    raise SystemExit(main())

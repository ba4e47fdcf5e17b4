"""Cut a slice of a demo run into a test fixture: its CAN log and the joint states of it.

    .venv/bin/python tools/slice_demo_run.py runs/demo test/data/demo_run_slice \\
        --start 46.0 --duration 0.3

The slice begins at the first SYNC at or after ``--start`` s of the run, and ends before
the first SYNC past ``--start + --duration``. Its frames are renamed to ``can0`` (a
platform's bus), and ``params.yaml`` is the run's own with that bus. The joint states
kept are the recorded rows of exactly the cycles a state node closes when fed the slice:
found in the run's ``joint_states.csv`` as one unbroken run of rows, position for
position (the run must have published every cycle: ``state.cycles_per_publish`` 1), or
the tool refuses and writes nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from spheroplat_ros.core.can.can_log import on_channel, read_can_log, write_can_log  # noqa: E402
from spheroplat_ros.core.motion.joint_scaling import JointScaling  # noqa: E402
from spheroplat_ros.core.runs.run_folder import RunFolder  # noqa: E402
from spheroplat_ros.core.state.platform_state import PlatformStateTracker  # noqa: E402

SYNC_ID = 0x080
CHANNEL = 'can0'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('run', type=Path, help='a run folder that spheroplat demo wrote')
    parser.add_argument('out', type=Path, help='the fixture folder to write')
    parser.add_argument('--start', type=float, required=True, help='s into the run')
    parser.add_argument('--duration', type=float, required=True, help='s of the slice')
    args = parser.parse_args(argv)
    run = RunFolder(args.run, create=False)
    params = run.read_parameters()
    if int(params['state.cycles_per_publish']) != 1:
        parser.error('the run published every Nth cycle only (state.cycles_per_publish)')
    origin = run.read_manifest().start_time_unix_s
    messages = read_can_log(run.can_log)
    syncs = [
        i
        for i, m in enumerate(messages)
        if m.arbitration_id == SYNC_ID and m.timestamp - origin >= args.start
    ]
    first = syncs[0]
    last = next(i for i in syncs if messages[i].timestamp - origin > args.start + args.duration)
    piece = on_channel(messages[first:last], CHANNEL)

    scaling = {j: JointScaling.from_parameters(params, j) for j in ('yaw', 'crank')}
    tracker = PlatformStateTracker.from_parameters(params)
    wanted = []
    for message in piece:
        tracker.feed_message(message)
        wanted += [
            (scaling['yaw'].to_counts(c.positions[0]), scaling['crank'].to_counts(c.positions[1]))
            for c in tracker.take_cycles()
        ]
    joints = run.read_table('joint_states')
    recorded = [
        (scaling['yaw'].to_counts(y), scaling['crank'].to_counts(c))
        for y, c in zip(joints['yaw_rad'], joints['crank_rad'], strict=True)
    ]
    starts = [
        k
        for k in range(len(recorded) - len(wanted) + 1)
        if recorded[k : k + len(wanted)] == wanted
    ]
    if len(starts) != 1:
        print(
            f'{len(wanted)} cycles of the slice found {len(starts)} times in '
            f'{run.table_path("joint_states")}: refusing',
            file=sys.stderr,
        )
        return 1
    rows = joints.data[starts[0] : starts[0] + len(wanted)]

    out = RunFolder(args.out)
    params['can.channel'] = CHANNEL
    out.write_parameters(params)
    frames = write_can_log(out.can_log, piece)
    out.write_table('joint_states', rows.tolist())
    print(
        f'{frames} frames, {len(rows)} cycles ({rows[0, 0]:.3f} to {rows[-1, 0]:.3f} s '
        f'of the run) -> {out.path}'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())

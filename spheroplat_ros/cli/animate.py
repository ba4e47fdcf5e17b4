"""``spheroplat animate RUN``: render a recorded run as a 3D animation (MP4 and GIF).

Reads the run folder that ``spheroplat demo`` or ``spheroplat record`` wrote (its
params.yaml, joint_states.csv, setpoint.csv, vehicle.csv) and writes
``animation.mp4`` and ``animation.gif`` into it (or where --mp4/--gif say).

Example::

    spheroplat animate runs/demo --fps 12 --duration 20
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from spheroplat_ros.viz.animation import AnimationResult


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``spheroplat animate``."""
    parser.add_argument('run', type=Path, help='run folder (e.g. runs/demo)')
    parser.add_argument(
        '--fps', type=float, default=12.0, help='frames per second of run time (default 12)'
    )
    parser.add_argument(
        '--start',
        type=float,
        default=0.0,
        metavar='S',
        help='run time of the first frame, s (default 0)',
    )
    parser.add_argument(
        '--duration',
        type=float,
        default=None,
        metavar='S',
        help='seconds of the run to render (default: all of it)',
    )
    parser.add_argument(
        '--gif-every',
        type=int,
        default=2,
        metavar='N',
        help='keep every N-th frame in the GIF (default 2)',
    )
    parser.add_argument(
        '--gif-width',
        type=int,
        default=640,
        metavar='PX',
        help='width of the GIF in pixels (default 640)',
    )
    parser.add_argument(
        '--mp4', type=Path, default=None, help='MP4 path (default RUN/animation.mp4)'
    )
    parser.add_argument(
        '--gif', type=Path, default=None, help='GIF path (default RUN/animation.gif)'
    )
    parser.add_argument('--no-gif', action='store_true', help='write the MP4 only')


def render(folder_path: Path, args: argparse.Namespace, title: str = '') -> AnimationResult:
    """Render a run folder as ``args`` say, with a progress line; returns the result."""
    from spheroplat_ros.cli.progress import ProgressLine
    from spheroplat_ros.core.runs.run_folder import (
        ANIMATION_GIF_FILE,
        ANIMATION_MP4_FILE,
        RunFolder,
    )
    from spheroplat_ros.viz.animation import AnimationOptions, animate_run
    from spheroplat_ros.viz.run_plot import RunSeries

    folder = RunFolder(folder_path, create=False)
    series = RunSeries.from_folder(folder)
    options = AnimationOptions(
        fps=args.fps,
        start_s=args.start,
        duration_s=args.duration,
        gif_every=args.gif_every,
        gif_width_px=args.gif_width,
    )
    mp4 = args.mp4 or folder.file(ANIMATION_MP4_FILE)
    gif = None if args.no_gif else (args.gif or folder.file(ANIMATION_GIF_FILE))
    bar: ProgressLine | None = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = ProgressLine('animate', total)
        bar.update(done, f'frame {done}/{total}')

    result = animate_run(series, mp4, gif, options, title=title or folder.name, progress=progress)
    if bar is not None:
        bar.close(f'{result.frames} frames in {result.render_s:.1f} s')
    return result


def run(args: argparse.Namespace) -> int:
    """Render the run; print where the files are."""
    from spheroplat_ros.core.runs.run_folder import RunFolderError

    try:
        result = render(args.run, args)
    except (RunFolderError, ValueError, OSError) as exc:
        print(f'spheroplat animate: {exc}')
        return 1
    print(
        f'animation: {result.mp4} ({result.frames} frames at {args.fps:g} fps)'
        + (f', {result.gif} ({result.gif_frames} frames)' if result.gif else '')
    )
    return 0

r"""``spheroplat evaluate``: score the motion cueing with a vestibular perception model.

Runs the cueing of the parameters file over built-in manoeuvres and/or recorded drives
and reports, per motion, how the perceived platform motion compares with the perceived
vehicle motion (``spheroplat_ros.core.runs.evaluation``). Exit status 1 if any run left the
workspace, 2 if an input could not be read.

Examples (from the repository root)::

    spheroplat evaluate --manoeuvre all --table
    spheroplat evaluate --input ../shared/extdata/vehicle_motion/comma2k19_example/imu_100hz.csv \\
        --json runs/evaluate/comma.json --plot runs/evaluate/comma.png
    spheroplat evaluate --input drive.csv --convention airsim --mode spherical
    spheroplat evaluate --algorithm washout,mpc --manoeuvre all --json -   # side by side
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

#: Columns of the Markdown table (docs/cueing.md embeds it; a test re-computes it).
TABLE_COLUMNS = (
    'motion',
    'mode',
    'f_x nRMSE',
    'f_x r',
    'f_x delay s',
    'f_y nRMSE',
    'f_y r',
    'ω_y nRMSE',
    'ω_z nRMSE',
    'ω_z r',
    'false cues',
    'false cue s',
    'tilt %',
    'yaw °',
    'in workspace',
)


#: Scores of each motion in the ``--algorithm`` comparison (JSON keys; SI units).
COMPARISON_SCORES = (
    'rmse_specific_force_x',
    'correlation_specific_force_x',
    'delay_s',
    'false_cues',
    'rmse_angular_velocity_z',
)


def comparison_scores(summary: dict[str, Any]) -> dict[str, Any]:
    """Return the :data:`COMPARISON_SCORES` of one evaluation summary (perceived, SI units)."""
    fx = summary['channels']['specific_force_x']
    wz = summary['channels']['angular_velocity_z']
    return {
        'rmse_specific_force_x': fx['rms_error'],
        'correlation_specific_force_x': fx['correlation'],
        'delay_s': fx['delay_s'],
        'false_cues': summary['false_cues'],
        'rmse_angular_velocity_z': wz['rms_error'],
    }


def comparison_table(scores: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Markdown table of ``{algorithm: {motion: scores}}``, the algorithms side by side."""
    algorithms = list(scores)
    motions = list(next(iter(scores.values())))
    short = ('f_x RMSE m/s²', 'f_x r', 'f_x delay s', 'false cues', 'ω_z RMSE rad/s')
    header = ['motion'] + [f'{a} {name}' for name in short for a in algorithms]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '|'.join('---' for _ in header) + '|']
    for motion in motions:
        cells = [motion]
        for key in COMPARISON_SCORES:
            for a in algorithms:
                value = scores[a][motion][key]
                digits = 3 if key.startswith('rmse') else 2
                cells.append(str(value) if key == 'false_cues' else _fmt(value, digits))
        lines.append('| ' + ' | '.join(cells) + ' |')
    means = ['mean']
    for key in COMPARISON_SCORES:
        for a in algorithms:
            values = [m[key] for m in scores[a].values() if m[key] is not None]
            means.append(
                _fmt(sum(values) / len(values), 3) if values and key.startswith('rmse') else ''
            )
    lines.append('| ' + ' | '.join(means) + ' |')
    return '\n'.join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the subcommand's options."""
    parser.add_argument(
        '--manoeuvre',
        metavar='NAME',
        help="a built-in manoeuvre, or 'all' (the default without --input)",
    )
    parser.add_argument(
        '--input',
        metavar='CSV',
        action='append',
        default=[],
        help='a recorded drive (comma2k19, balzer82 or generic CSV); repeatable',
    )
    parser.add_argument(
        '--convention', metavar='PRESET', help='input convention of a generic CSV (default rep103)'
    )
    parser.add_argument(
        '--mode',
        choices=('heading', 'spherical'),
        help='override cueing.mode of the parameters file',
    )
    parser.add_argument(
        '--params',
        metavar='YAML',
        help='parameters file (default: the shipped config/platform.yaml)',
    )
    parser.add_argument('--json', metavar='PATH', help="write the scores as JSON ('-': stdout)")
    parser.add_argument(
        '--plot', metavar='PNG', help='plot vehicle vs platform (several motions: PNG_<name>.png)'
    )
    parser.add_argument('--table', action='store_true', help='print a Markdown table')
    parser.add_argument(
        '--algorithm',
        metavar='NAMES',
        help='compare cueing algorithms (comma-separated: washout,mpc); --json and --table '
        'then give {algorithm: {motion: scores}} and the algorithms side by side',
    )
    parser.add_argument(
        '--preview',
        action='store_true',
        help='the MPC previews the known future of each motion (cueing.preview)',
    )


def _fmt(value: Any, digits: int = 2) -> str:
    return '–' if value is None else f'{value:.{digits}f}'


def table_row(summary: dict[str, Any]) -> list[str]:
    """Return one Markdown table row (see :data:`TABLE_COLUMNS`) of an evaluation summary."""
    c = summary['channels']
    fx, fy = c['specific_force_x'], c['specific_force_y']
    wy, wz = c['angular_velocity_y'], c['angular_velocity_z']
    ws = summary['workspace']
    false_s = sum(ch['false_cue_s'] for ch in c.values())
    return [
        summary['manoeuvre'],
        summary['mode'],
        _fmt(fx['normalised_rms_error']),
        _fmt(fx['correlation']),
        _fmt(fx['delay_s']),
        _fmt(fy['normalised_rms_error']),
        _fmt(fy['correlation']),
        _fmt(wy['normalised_rms_error']),
        _fmt(wz['normalised_rms_error']),
        _fmt(wz['correlation']),
        str(summary['false_cues']),
        _fmt(false_s, 1),
        f'{100.0 * ws["tilt_fraction"]:.0f}',
        f'{ws["max_yaw_deg"]:.0f}',
        'yes' if summary['within_workspace'] else 'NO',
    ]


def markdown_table(summaries: list[dict[str, Any]]) -> str:
    """Return the Markdown table of several evaluation summaries."""
    lines = [
        '| ' + ' | '.join(TABLE_COLUMNS) + ' |',
        '|' + '|'.join('---' for _ in TABLE_COLUMNS) + '|',
    ]
    lines += ['| ' + ' | '.join(table_row(s)) + ' |' for s in summaries]
    return '\n'.join(lines)


def run(args: argparse.Namespace) -> int:
    """Evaluate and report; see the module docstring for the exit status."""
    import dataclasses

    from spheroplat_ros.core.config import ConfigError, load_parameters
    from spheroplat_ros.core.cueing.input_conventions import ConventionError
    from spheroplat_ros.core.cueing.parameters import ALGORITHMS
    from spheroplat_ros.core.cueing.washout import CueingConfig, CueingError
    from spheroplat_ros.core.runs.evaluation import evaluate
    from spheroplat_ros.core.runs.manoeuvres import (
        MANOEUVRES,
        DriveFormatError,
        load_drive,
        manoeuvre,
    )

    try:
        params = load_parameters(args.params)
        config = CueingConfig.from_parameters(params)
    except (ConfigError, CueingError) as exc:
        print(f'spheroplat evaluate: {exc}', file=sys.stderr)
        return 2
    if args.mode:
        config = dataclasses.replace(config, mode=args.mode)
    if args.preview:
        config = dataclasses.replace(config, preview=True)
    algorithms = [a.strip() for a in args.algorithm.split(',')] if args.algorithm else []
    unknown = [a for a in algorithms if a not in ALGORITHMS]
    if unknown:
        print(
            f'spheroplat evaluate: unknown algorithm {unknown[0]!r}; known: '
            f'{", ".join(ALGORITHMS)}',
            file=sys.stderr,
        )
        return 2
    names: list[str] = []
    if args.manoeuvre == 'all' or (args.manoeuvre is None and not args.input):
        names = list(MANOEUVRES)
    elif args.manoeuvre:
        if args.manoeuvre not in MANOEUVRES:
            print(
                f'spheroplat evaluate: unknown manoeuvre {args.manoeuvre!r}; known: '
                f'{", ".join(MANOEUVRES)}, all',
                file=sys.stderr,
            )
            return 2
        names = [args.manoeuvre]
    try:
        motions = [manoeuvre(n) for n in names]
        motions += [load_drive(path, args.convention) for path in args.input]
    except (OSError, DriveFormatError, ConventionError) as exc:
        print(f'spheroplat evaluate: {exc}', file=sys.stderr)
        return 2
    if algorithms:
        if args.manoeuvre == 'all' and not args.input:  # the standard set: and both drives
            motions += recorded_drives()
        return _compare(args, params, config, algorithms, motions)
    summaries = []
    for motion in motions:
        evaluation = evaluate(params, motion, config)
        s = evaluation.summary
        summaries.append(s)
        if args.plot:
            from spheroplat_ros.viz.evaluation_plot import plot_evaluation

            target = Path(args.plot)
            if len(motions) > 1:
                target = target.with_name(f'{target.stem}_{motion.name}{target.suffix or ".png"}')
            plot_evaluation(evaluation, target)
            s['plot'] = str(target)
        if args.json != '-' and not args.table:
            fx = s['channels']['specific_force_x']
            print(
                f'{s["manoeuvre"]:14s} {s["mode"]:9s} f_x r {_fmt(fx["correlation"])} '
                f'nRMSE {_fmt(fx["normalised_rms_error"])}  false cues {s["false_cues"]:4d}  '
                f'tilt {100 * s["workspace"]["tilt_fraction"]:3.0f} %  '
                f'{"in" if s["within_workspace"] else "OUTSIDE"} the workspace'
            )
    if args.table:
        print(markdown_table(summaries))
    if args.json:
        _write_json(args.json, summaries if len(summaries) > 1 else summaries[0])
    return 0 if all(s['within_workspace'] for s in summaries) else 1


def recorded_drives() -> list[Any]:
    """Load the standard set's recorded drives (:data:`RECORDED_DRIVES`) that exist here.

    They live in ``../shared/extdata`` beside the repository, not in it.
    """
    from spheroplat_ros.core.runs.manoeuvres import RECORDED_DRIVES, load_drive

    shared = Path(__file__).resolve().parents[2].parent / 'shared' / 'extdata'
    return [load_drive(shared / d) for d in RECORDED_DRIVES if (shared / d).exists()]


def _compare(
    args: argparse.Namespace,
    params: dict[str, Any],
    config: Any,
    algorithms: list[str],
    motions: list[Any],
) -> int:
    """Score every motion with every algorithm: JSON {algorithm: {motion: scores}}, table."""
    import dataclasses

    from spheroplat_ros.core.runs.evaluation import evaluate

    scores: dict[str, dict[str, dict[str, Any]]] = {}
    inside = True
    for algorithm in algorithms:
        chosen = dataclasses.replace(config, algorithm=algorithm)
        scores[algorithm] = {}
        for motion in motions:
            summary = evaluate(params, motion, chosen).summary
            inside = inside and bool(summary['within_workspace'])
            scores[algorithm][motion.name] = comparison_scores(summary)
    if args.table:
        print(comparison_table(scores))
    if args.json:
        _write_json(args.json, scores)
    return 0 if inside else 1


def _write_json(target: str, data: Any) -> None:
    """Print ``data`` as JSON (``target`` '-') or write it to the file ``target``."""
    text = json.dumps(data, indent=2)
    if target == '-':
        print(text)
    else:
        out = Path(target)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + '\n')

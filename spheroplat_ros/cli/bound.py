"""``spheroplat bound``: the least perceived f_x error any cueing controller can reach.

For the standard manoeuvre set (the built-in manoeuvres and both recorded drives) and
for two families of motions that agree until they end (steps held 2 to 16 s, brakings
from 4 to 24 m/s), prints the washout's perceived f_x RMSE beside the floors of
:mod:`spheroplat_ros.core.runs.cueing_bound`: clairvoyant, onset hidden, and causal
over the family. docs/cueing.md embeds both tables; a test recomputes them.

Examples (from the repository root)::

    spheroplat bound --table
    spheroplat bound --json - --plot docs/cueing/floors.png
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

#: Columns of the two tables (m/s² unless marked).
SET_COLUMNS = ('motion', 'washout', 'best, onset hidden', 'best, clairvoyant')
FAMILY_COLUMNS = (
    'motion',
    'washout',
    'best causal over the family',
    'causal / washout %',
    'best, onset hidden',
    'best, clairvoyant',
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the subcommand's options."""
    parser.add_argument(
        '--params',
        metavar='YAML',
        help='parameters file (default: the shipped config/platform.yaml)',
    )
    parser.add_argument('--table', action='store_true', help='print both Markdown tables')
    parser.add_argument('--json', metavar='PATH', help="write the numbers as JSON ('-': stdout)")
    parser.add_argument(
        '--plot', metavar='PNG', help="draw the families' plans (docs/cueing/floors.png)"
    )


def _fmt(value: float | None) -> str:
    return '–' if value is None else f'{value:.3f}'


def set_table(rows: dict[str, dict[str, float | None]]) -> str:
    """Return the standard set's table, with its mean row (see :func:`set_means`)."""
    lines = ['| ' + ' | '.join(SET_COLUMNS) + ' |', '|' + '---|' * len(SET_COLUMNS)]
    for name, r in rows.items():
        cells = [name, _fmt(r['washout']), _fmt(r['onset_hidden']), _fmt(r['clairvoyant'])]
        lines.append('| ' + ' | '.join(cells) + ' |')
    lines.append('| ' + ' | '.join(['mean', *(_fmt(v) for v in set_means(rows))]) + ' |')
    return '\n'.join(lines)


def set_means(rows: dict[str, dict[str, float | None]]) -> tuple[float, float, float]:
    """Return the set's means of the washout, the onset-hidden and the clairvoyant floors.

    Where a motion has no onset to hide, its clairvoyant floor counts in the second.
    """
    n = len(rows)
    washout = sum(float(r['washout'] or 0.0) for r in rows.values()) / n
    hidden = sum(
        float(r['onset_hidden'] if r['onset_hidden'] is not None else r['clairvoyant'] or 0.0)
        for r in rows.values()
    )
    clairvoyant = sum(float(r['clairvoyant'] or 0.0) for r in rows.values()) / n
    return washout, hidden / n, clairvoyant


def family_table(families: dict[str, dict[str, dict[str, float | None]]]) -> str:
    """Return both families' table, each family with its mean row."""
    lines = ['| ' + ' | '.join(FAMILY_COLUMNS) + ' |', '|' + '---|' * len(FAMILY_COLUMNS)]
    for family, members in families.items():
        for label, r in [*members.items(), (f'{family}: mean', _mean(members))]:
            ratio = 100.0 * float(r['causal'] or 0.0) / float(r['washout'] or 1.0)
            cells = [
                label,
                _fmt(r['washout']),
                _fmt(r['causal']),
                f'{ratio:.1f}',
                _fmt(r['onset_hidden']),
                _fmt(r['clairvoyant']),
            ]
            lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _mean(members: dict[str, dict[str, float | None]]) -> dict[str, float | None]:
    keys = ('washout', 'causal', 'onset_hidden', 'clairvoyant')
    return {k: sum(float(r[k] or 0.0) for r in members.values()) / len(members) for k in keys}


def compute(params: dict[str, Any]) -> dict[str, Any]:
    """``{'set': {motion: row}, 'families': {family: {label: row}}}``, RMS errors in m/s²."""
    import dataclasses

    from spheroplat_ros.cli.evaluate import recorded_drives
    from spheroplat_ros.core.cueing.washout import CueingConfig
    from spheroplat_ros.core.runs.cueing_bound import (
        TiltEnvelope,
        families,
        family_bounds,
        motion_bounds,
    )
    from spheroplat_ros.core.runs.evaluation import evaluate
    from spheroplat_ros.core.runs.manoeuvres import MANOEUVRES, manoeuvre

    config = dataclasses.replace(CueingConfig.from_parameters(params), algorithm='washout')
    envelope = TiltEnvelope.from_parameters(params)

    def washout(motion: Any) -> float:
        summary = evaluate(params, motion, config).summary
        return float(summary['channels']['specific_force_x']['rms_error'])

    standard = [manoeuvre(n) for n in MANOEUVRES] + recorded_drives()
    result: dict[str, Any] = {'set': {}, 'families': {}}
    for motion in standard:
        floors = motion_bounds(motion, envelope)
        result['set'][motion.name] = {'washout': washout(motion), **floors}
    for family, labelled in families().items():
        members = [m for _, m in labelled]
        rows = family_bounds(members, envelope)
        result['families'][family] = {
            label: {'washout': washout(m), **row}
            for (label, m), row in zip(labelled, rows, strict=True)
        }
    return result


def run(args: argparse.Namespace) -> int:
    """Compute and print; exit status 2 if the parameters cannot be read."""
    from spheroplat_ros.core.config import ConfigError, load_parameters
    from spheroplat_ros.core.cueing.washout import CueingError

    try:
        params = dict(load_parameters(args.params))
        result = compute(params)
    except (ConfigError, CueingError) as exc:
        print(f'spheroplat bound: {exc}', file=sys.stderr)
        return 2
    if args.table or not args.json:
        print(set_table(result['set']))
        print()
        print(family_table(result['families']))
    if args.json:
        text = json.dumps(result, indent=2)
        if args.json == '-':
            print(text)
        else:
            with open(args.json, 'w', encoding='utf-8') as out:
                out.write(text + '\n')
    if args.plot:
        from spheroplat_ros.viz.bound_plot import plot_floors

        plot_floors(params, args.plot)
    return 0

"""The evaluation tables in docs/cueing.md, recomputed from the same code and parameters.

Tolerances: ±0.01 on nRMSE and correlation coefficients, ±0.02 s on delays, ±1 on
false-cue counts, ±0.2 s on false-cue durations, ±1 on tilt % and yaw degrees (floating
point differences between machines, not behaviour); the workspace verdict exactly.
"""

import dataclasses
import re

import numpy as np
import pytest

from spheroplat_ros.cli.evaluate import TABLE_COLUMNS, table_row
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.cueing.washout import CueingConfig
from spheroplat_ros.core.runs.evaluation import evaluate
from spheroplat_ros.core.runs.manoeuvres import MANOEUVRES, load_drive, manoeuvre

from conftest import EXTDATA, REPO_ROOT

DOC = REPO_ROOT / 'docs' / 'cueing.md'
DRIVES = [
    EXTDATA / 'vehicle_motion' / 'comma2k19_example' / 'imu_100hz.csv',
    EXTDATA / 'vehicle_motion' / 'balzer82_carpc' / '2014-03-26-000-Data.csv',
]
TOLERANCE = {
    'f_x nRMSE': 0.01,
    'f_x r': 0.01,
    'f_x delay s': 0.02,
    'f_y nRMSE': 0.01,
    'f_y r': 0.01,
    'ω_y nRMSE': 0.01,
    'ω_z nRMSE': 0.01,
    'ω_z r': 0.01,
    'false cues': 1,
    'false cue s': 0.2,
    'tilt %': 1,
    'yaw °': 1,
}


def _table_lines(marker):
    """The Markdown table rows between ``<!-- marker:start -->`` and its end in the doc."""
    text = DOC.read_text()
    block = re.search(rf'<!-- {marker}:start -->\n(.*?)<!-- {marker}:end -->', text, re.S)
    assert block, f'docs/cueing.md has no {marker} table'
    return [ln for ln in block.group(1).strip().splitlines() if ln.startswith('|')]


def _documented(mode):
    lines = _table_lines(f'evaluation-table {mode}')
    header = [c.strip() for c in lines[0].strip('|').split('|')]
    assert tuple(header) == TABLE_COLUMNS
    return {
        row[0]: dict(zip(header, row, strict=True))
        for row in ([c.strip() for c in ln.strip('|').split('|')] for ln in lines[2:])
    }


@pytest.fixture(scope='module')
def motions():
    return [manoeuvre(name) for name in MANOEUVRES] + [load_drive(p) for p in DRIVES]


@pytest.mark.parametrize('mode', ['heading', 'spherical'])
def test_documented_scores_are_what_the_code_measures(mode, motions):
    params = load_parameters()
    config = dataclasses.replace(CueingConfig.from_parameters(params), mode=mode)
    documented = _documented(mode)
    assert set(documented) == {m.name for m in motions}
    for motion in motions:
        summary = evaluate(params, motion, config).summary
        measured = dict(zip(TABLE_COLUMNS, table_row(summary), strict=True))
        doc = documented[motion.name]
        assert measured['mode'] == doc['mode'] == mode
        assert measured['in workspace'] == doc['in workspace'] == 'yes', motion.name
        for column, tolerance in TOLERANCE.items():
            got, want = measured[column], doc[column]
            if '–' in (got, want):
                assert got == want, (motion.name, column, got, want)
            else:
                assert float(got) == pytest.approx(float(want), abs=tolerance + 1e-9), (
                    motion.name,
                    column,
                    got,
                    want,
                )


# --------------------------------------------------------------------------- MPC vs washout
COMPARISON_TOLERANCE = {
    'rmse_specific_force_x': 0.005,
    'correlation_specific_force_x': 0.01,
    'delay_s': 0.02,
    'false_cues': 1,
    'rmse_angular_velocity_z': 0.002,
}
#: False cues are counts of threshold crossings (perceived against vehicle, sign and
#: size): a sample near the threshold flips one either way for a last-bit difference in
#: the solves. Over balzer82's 10 minutes the MPC's count came out 164 in a fresh clone
#: beside a busy loop against 166 documented (same commit, same wheels): 2 % of a count,
#: 1 at least.
FALSE_CUES_RELATIVE = 0.02


def _documented_comparison(name):
    return _parse('\n'.join(_table_lines(f'comparison-table {name}')))


def _comparison_scores(motions, algorithm, preview):
    from spheroplat_ros.cli.evaluate import comparison_scores

    params = load_parameters()
    config = dataclasses.replace(
        CueingConfig.from_parameters(params), algorithm=algorithm, preview=preview
    )
    scores = {}
    for motion in motions:
        summary = evaluate(params, motion, config).summary
        assert summary['within_workspace'], (algorithm, motion.name)
        scores[motion.name] = comparison_scores(summary)
    return scores


@pytest.fixture(scope='module')
def washout_scores(motions):
    return _comparison_scores(motions, 'washout', preview=False)  # preview: MPC only


@pytest.mark.slow
@pytest.mark.timeout(1800)  # the MPC over 11 motions, 8 minutes of driving, at 250 Hz
@pytest.mark.parametrize('preview', [False, True], ids=['held input', 'preview'])
def test_documented_mpc_comparison_is_what_the_code_measures(preview, motions, washout_scores):
    from spheroplat_ros.cli.evaluate import COMPARISON_SCORES, comparison_table

    scores = {'washout': washout_scores, 'mpc': _comparison_scores(motions, 'mpc', preview)}
    # the table as `spheroplat evaluate --algorithm washout,mpc --table` prints it
    measured = _parse(comparison_table(scores))
    documented = _documented_comparison('preview' if preview else 'held')
    assert set(documented) == set(measured)
    for motion, row in documented.items():
        for column, want in row.items():
            got = measured[motion][column]
            key = next((k for k in COMPARISON_SCORES if _column_of(k) in column), None)
            if column == 'motion' or key is None or '–' in (got, want) or '' in (got, want):
                assert got == want, (motion, column, got, want)
                continue
            tolerance = COMPARISON_TOLERANCE[key]
            if key == 'false_cues':  # a count of threshold crossings: relative when large
                tolerance = max(tolerance, FALSE_CUES_RELATIVE * float(want))
            assert float(got) == pytest.approx(float(want), abs=tolerance + 1e-9), (
                motion,
                column,
                got,
                want,
            )
    mean = {a: np.mean([s['rmse_specific_force_x'] for s in scores[a].values()]) for a in scores}
    if preview:  # the Done-when: at most 85 % of the washout's
        assert mean['mpc'] <= 0.85 * mean['washout']


def _column_of(key):
    return {
        'rmse_specific_force_x': 'f_x RMSE',
        'correlation_specific_force_x': 'f_x r',
        'delay_s': 'f_x delay',
        'false_cues': 'false cues',
        'rmse_angular_velocity_z': 'ω_z RMSE',
    }[key]


def _parse(table):
    lines = table.splitlines()
    header = [c.strip() for c in lines[0].strip('|').split('|')]
    return {
        cells[0]: dict(zip(header, cells, strict=True))
        for cells in ([c.strip() for c in ln.strip('|').split('|')] for ln in lines[2:])
    }

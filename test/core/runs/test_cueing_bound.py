"""The floors of ``core.runs.cueing_bound``: a model that is the evaluator's, plans that keep
the envelope, bounds that every algorithm respects, and the tables of docs/cueing.md."""

import dataclasses
import math
import re

import numpy as np
import pytest

from spheroplat_ros.cli.bound import FAMILY_COLUMNS, SET_COLUMNS, compute, family_table, set_table
from spheroplat_ros.cli.main import main
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.cueing.washout import CueingConfig
from spheroplat_ros.core.physics import STANDARD_GRAVITY
from spheroplat_ros.core.runs.cueing_bound import (
    KNOT_PERIODS,
    TiltEnvelope,
    families,
    least_causal_error,
    least_error,
    model_error,
    onset_index,
    perceived_vehicle,
)
from spheroplat_ros.core.runs.evaluation import evaluate
from spheroplat_ros.core.runs.manoeuvres import braking_stop, lane_change, load_drive, step

from conftest import EXTDATA, REPO_ROOT

COMMA = EXTDATA / 'vehicle_motion' / 'comma2k19_example' / 'imu_100hz.csv'
#: The model leaves out the head's own acceleration and samples at the knots: it scored
#: the washout 0.0021 m/s² low on the braking stop, less elsewhere.
MODEL_TOLERANCE = 0.005


@pytest.fixture(scope='module')
def params():
    return dict(load_parameters())


@pytest.fixture(scope='module')
def envelope(params):
    return TiltEnvelope.from_parameters(params)


def _evaluate(params, motion, algorithm='washout', preview=False):
    config = dataclasses.replace(
        CueingConfig.from_parameters(params), algorithm=algorithm, preview=preview
    )
    return evaluate(params, motion, config)


def test_the_envelope_relaxes_the_cueings_tilt_limits(params, envelope):
    config = CueingConfig.from_parameters(params)
    alpha = float(params['limits.tilt'])
    g = STANDARD_GRAVITY
    assert envelope.force_limit_mps2 == pytest.approx(g * math.sin(alpha))
    assert envelope.force_rate_limit_mps3 == pytest.approx(g * config.tilt_rate_limit)
    # |F̈| = g·|cos θ·θ̈ − sin θ·θ̇²| over the whole range, sampled: never above the bound
    tilt = np.linspace(-alpha, alpha, 201)[:, None]
    rate = np.linspace(-1.0, 1.0, 21)[None, :] * config.tilt_rate_limit
    for accel in (-config.tilt_acceleration_limit, config.tilt_acceleration_limit):
        f_ddot = g * np.abs(np.cos(tilt) * accel - np.sin(tilt) * rate**2)
        assert f_ddot.max() <= envelope.force_acceleration_limit_mps4 + 1e-12
    assert envelope.knot_period_s == pytest.approx(KNOT_PERIODS * config.dt)


@pytest.mark.parametrize('motion', [braking_stop(), step(), lane_change()], ids=lambda m: m.name)
def test_the_error_model_scores_a_tilt_as_the_evaluator_does(params, envelope, motion):
    evaluation = _evaluate(params, motion)
    force = -STANDARD_GRAVITY * np.sin(evaluation.tilt[::KNOT_PERIODS])
    target = perceived_vehicle(motion, envelope)
    np.testing.assert_array_equal(
        target, evaluation.vehicle_perceived['specific_force_x'][::KNOT_PERIODS]
    )
    model = float(np.sqrt(np.mean(model_error(force, target, envelope) ** 2)))
    scored = evaluation.summary['channels']['specific_force_x']['rms_error']
    assert model == pytest.approx(scored, abs=MODEL_TOLERANCE)


def test_a_platform_without_limits_renders_the_vehicle_exactly(envelope):
    """Ground truth: with the envelope opened up, the vehicle's own f_x is feasible and
    perceived as the vehicle's, so the least error is zero (to the solver's tolerance)."""
    unlimited = dataclasses.replace(
        envelope,
        force_limit_mps2=1e3,
        force_rate_limit_mps3=1e4,
        force_acceleration_limit_mps4=1e7,
    )
    assert least_error(step(), unlimited).rms_error < 2e-3


def test_the_plan_keeps_the_envelope_and_stays_at_rest_while_the_onset_is_hidden(envelope):
    motion = braking_stop()
    onset = onset_index(motion, envelope)
    assert onset * envelope.knot_period_s == pytest.approx(2.0)  # the braking starts at 2 s
    bound = least_error(motion, envelope, hidden_until=onset)
    force, h = bound.force_mps2, envelope.knot_period_s
    slack = 1e-5
    assert np.all(np.abs(force) <= envelope.force_limit_mps2 + slack)
    assert np.all(np.abs(np.diff(force)) <= envelope.force_rate_limit_mps3 * h + slack)
    second = np.diff(force, 2)
    assert np.all(np.abs(second) <= envelope.force_acceleration_limit_mps4 * h * h + slack)
    np.testing.assert_allclose(force[: onset + 1], 0.0, atol=slack)
    assert np.max(np.abs(force[onset + 1 : onset + 10])) > 0.01  # and then it moves
    error = model_error(force, bound.perceived_vehicle_mps2, envelope)
    assert float(np.sqrt(np.mean(error**2))) == pytest.approx(bound.rms_error, abs=1e-6)


def test_a_motion_without_an_onset_is_refused_where_one_is_needed(envelope):
    with pytest.raises(ValueError, match='no onset'):
        onset_index(lane_change(), envelope)  # f_x stays zero
    with pytest.raises(ValueError, match='no onset'):
        onset_index(load_drive(COMMA), envelope)  # already moving at its first sample


def test_less_knowledge_never_lowers_the_floor(envelope):
    """Tied plans (causal) ≥ onset hidden ≥ clairvoyant, for every member; and the tied
    plans are one plan as long as the inputs agree."""
    members = [step(hold=h) for h in (2.0, 5.0, 9.0)]
    hidden = [onset_index(m, envelope) for m in members]
    causal = least_causal_error(members, envelope, hidden)
    for motion, tied, index in zip(members, causal, hidden, strict=True):
        alone = least_error(motion, envelope, hidden_until=index).rms_error
        clairvoyant = least_error(motion, envelope).rms_error
        assert tied.rms_error >= alone - 1e-4 >= clairvoyant - 2e-4
    # the inputs agree until the shorter step starts to fall, 2.05 s + its hold: the plans too
    h = envelope.knot_period_s
    for shorter, longer, hold in ((causal[0], causal[1], 2.0), (causal[1], causal[2], 5.0)):
        common = int((2.05 + hold) / h)
        np.testing.assert_allclose(
            shorter.force_mps2[:common], longer.force_mps2[:common], atol=1e-5
        )
        later = common + int(1.0 / h)  # a second later the shorter one is on its way back
        assert abs(shorter.force_mps2[later] - longer.force_mps2[later]) > 0.05


@pytest.mark.parametrize('motion', [braking_stop(), step()], ids=lambda m: m.name)
def test_every_algorithm_scores_at_or_above_its_floor(params, envelope, motion):
    hidden = least_error(motion, envelope, onset_index(motion, envelope)).rms_error
    clairvoyant = least_error(motion, envelope).rms_error
    for algorithm in ('washout', 'mpc'):
        held = _evaluate(params, motion, algorithm).summary
        assert held['channels']['specific_force_x']['rms_error'] >= hidden - MODEL_TOLERANCE
    preview = _evaluate(params, motion, 'mpc', preview=True).summary  # sees the onset coming
    assert preview['channels']['specific_force_x']['rms_error'] >= clairvoyant - MODEL_TOLERANCE


def test_bad_parameters_are_refused_with_exit_status_2(tmp_path, capsys):
    shipped = (REPO_ROOT / 'config' / 'platform.yaml').read_text()
    bad = tmp_path / 'bad.yaml'
    bad.write_text(re.sub(r'tilt_rate_limit: [0-9.e-]+', 'tilt_rate_limit: -1.0', shipped))
    assert main(['bound', '--params', str(bad)]) == 2
    assert 'tilt_rate_limit' in capsys.readouterr().err


# --------------------------------------------------------------------------- the doc's tables
DOC = REPO_ROOT / 'docs' / 'cueing.md'
TABLE_TOLERANCE = 0.005  # m/s²; the ratio column ±0.5 %


def _documented(marker):
    pattern = rf'<!-- {marker}:start -->\n(.*?)<!-- {marker}:end -->'
    block = re.search(pattern, DOC.read_text(), re.S)
    assert block, f'docs/cueing.md has no {marker} table'
    return block.group(1).strip()


def _cells(table):
    lines = [ln for ln in table.splitlines() if ln.startswith('|')]
    return [[c.strip() for c in ln.strip('|').split('|')] for ln in lines]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_documented_floors_are_what_the_code_computes(params):
    result = compute(params)
    assert len(result['set']) == 11  # the standard set: nine manoeuvres, two drives
    assert list(result['families']) == list(families())
    for marker, measured, columns in (
        ('bound-table set', set_table(result['set']), SET_COLUMNS),
        ('bound-table families', family_table(result['families']), FAMILY_COLUMNS),
    ):
        got, want = _cells(measured), _cells(_documented(marker))
        assert got[0] == want[0] == list(columns)
        assert [r[0] for r in got] == [r[0] for r in want]
        for g_row, w_row in zip(got[2:], want[2:], strict=True):
            for column, g, w in zip(columns[1:], g_row[1:], w_row[1:], strict=True):
                if '–' in (g, w):
                    assert g == w, (g_row[0], column)
                else:
                    tolerance = 0.5 if column.endswith('%') else TABLE_TOLERANCE
                    assert float(g) == pytest.approx(float(w), abs=tolerance), (g_row[0], column)

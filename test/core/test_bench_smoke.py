"""bench/bench_kinematics.py runs at tiny sizes and its naive reference agrees (no timing)."""

import json
import math

import numpy as np
import pytest

from conftest import load_bench


@pytest.fixture(scope='module')
def bench():
    return load_bench('bench_kinematics')


def test_naive_reference_agrees_with_the_closed_form(bench):
    kin = bench.shipped_kinematics()
    lo, hi = kin.crank_limits(math.radians(20.0))
    crank = np.linspace(lo, hi, 15)
    tilt = kin.tilt(crank)
    np.testing.assert_allclose(bench.naive_forward(kin, crank), tilt, atol=1e-10)
    np.testing.assert_allclose(bench.naive_inverse(kin, tilt), crank, atol=1e-10)


def test_naive_reference_is_a_real_solve_not_the_closed_form(bench):
    kin = bench.shipped_kinematics()
    calls = []
    real_forward = kin.forward
    kin.forward = lambda c: calls.append(c) or real_forward(c)
    bench.naive_forward(kin, np.array([0.1, 0.2]))
    assert len(calls) == 1  # only for the neutral starting guess, once per batch


def test_run_reports_every_case_and_writes_json(bench, tmp_path, capsys):
    out = tmp_path / 'bench' / 'kinematics.json'
    assert (
        bench.main(
            [
                '--size',
                '200',
                '--scalar-calls',
                '5',
                '--naive-samples',
                '4',
                '--repeats',
                '1',
                '--json',
                str(out),
            ]
        )
        == 0
    )
    results = json.loads(out.read_text())
    assert set(results['speedup_vs_naive']) == {
        'forward_scalar',
        'forward_array',
        'inverse_scalar',
        'inverse_array',
    }
    assert all(v > 0.0 for v in results['seconds_per_item'].values())
    assert results['agreement']['forward_max_abs_rad'] < 1e-10
    assert results['agreement']['inverse_max_abs_rad'] < 1e-10
    assert 'naive / this' in capsys.readouterr().out

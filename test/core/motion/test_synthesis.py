"""Linkage synthesis: the scores against brute force, the search against sampling, the CLI.

Ground truths: PlatformKinematics (pinned by test_kinematics.py) for the batch model, the
potential energy's finite difference for the virtual-work torque, dense sampling for the
envelope and the worst head deviation, random designs for the claim "most compact".
"""

import itertools
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.kinematics import (
    AssemblyError,
    LinkageGeometry,
    PlatformKinematics,
)
from spheroplat_ros.core.motion.synthesis import (
    Requirements,
    _batch,
    _batch_scores,
    crank_torque,
    design_table,
    evaluate,
    geometry_from_variables,
    round_design,
    synthesise,
    variables_from_geometry,
)
from spheroplat_ros.core.physics import STANDARD_GRAVITY

from conftest import REPO_ROOT

REQ = Requirements()
SPHEROPLAT = Path(sys.executable).parent / 'spheroplat'


@pytest.fixture(scope='module')
def result():
    return synthesise(REQ, resolution=0.001)


# --------------------------------------------------------------------------- the model
@pytest.mark.parametrize('assembly', ['above', 'below'])
def test_batch_model_agrees_with_the_kinematics_core(assembly):
    rng = np.random.default_rng(11)
    tilt = np.linspace(-REQ.tilt_limit, REQ.tilt_limit, 21)
    checked = 0
    for l0, l2, y0 in rng.uniform(0.1, 1.5, (60, 3)):
        try:
            kin = PlatformKinematics(geometry_from_variables(l0, l2, y0, assembly, 1.22))
            pose = kin.forward(kin.crank_from_tilt(tilt))
        except AssemblyError:
            continue
        except ValueError:  # ±α out of this linkage's reach: the batch must say invalid
            scores = _batch_scores(_batch(l0, l2, y0, assembly, 1.22, tilt), 1.22)
            assert not scores['valid']
            continue
        batch = _batch(l0, l2, y0, assembly, 1.22, tilt)
        np.testing.assert_allclose(batch.joint_b, pose.joint_b, atol=1e-12)
        np.testing.assert_allclose(batch.joint_c, pose.joint_c, atol=1e-12)
        np.testing.assert_allclose(batch.head, pose.head, atol=1e-12)
        np.testing.assert_allclose(batch.pivot_a[0], kin.pivot_a, atol=1e-12)
        assert np.all(batch.branch_ok) and np.all(batch.ik_ratio < 1.0)
        checked += 1
    assert checked > 20


def test_design_variables_round_trip():
    geometry = geometry_from_variables(0.3, 0.9, 0.7, 'below', 1.22)
    np.testing.assert_allclose(variables_from_geometry(geometry), (0.3, 0.9, 0.7), atol=1e-12)
    kin = PlatformKinematics(geometry)
    assert kin.pivot_a[1] == pytest.approx(0.7) and kin.pivot_d[0] - kin.pivot_a[0] == 0.3


def test_crank_torque_is_the_derivative_of_the_potential_energy():
    kin = PlatformKinematics(geometry_from_variables(0.1, 0.922, 1.09, 'below', 1.22))
    mass, com = 120.0, 0.5
    lo, hi = kin.crank_limits(REQ.tilt_limit)
    crank = np.linspace(lo, hi, 25)

    def potential(c):
        pose = kin.forward(c)
        return mass * STANDARD_GRAVITY * (pose.rod_centre[..., 1] + com * np.cos(pose.tilt))

    step = 1e-6
    numeric = (potential(crank + step) - potential(crank - step)) / (2 * step)
    np.testing.assert_allclose(crank_torque(kin, crank, mass, com), numeric, rtol=1e-6, atol=1e-6)
    # holding the chair tilted forward takes a torque against gravity's restoring one
    forward_crank = float(kin.crank_from_tilt(REQ.tilt_limit))
    assert abs(float(crank_torque(kin, forward_crank, mass, com))) > 100.0
    assert float(crank_torque(kin, 0.0, mass, com)) == pytest.approx(0.0, abs=1e-9)


def test_evaluate_matches_dense_brute_force():
    geometry = geometry_from_variables(0.1, 0.922, 1.09, 'below', 1.22)
    design = evaluate(geometry, REQ)
    kin = PlatformKinematics(geometry)
    tilt = np.linspace(-REQ.tilt_limit, REQ.tilt_limit, 200_001)
    pose = kin.forward(kin.crank_from_tilt(tilt))
    deviation = np.hypot(pose.head[:, 0], pose.head[:, 1] - 1.22)
    assert design.head_deviation == pytest.approx(float(np.max(deviation)), abs=1e-9)
    points = np.concatenate([pose.joint_b, pose.joint_c, kin.pivot_a[None], kin.pivot_d[None]])
    assert design.envelope_width == pytest.approx(float(np.ptp(points[:, 0])), abs=1e-7)
    assert design.envelope_height == pytest.approx(float(np.ptp(points[:, 1])), abs=1e-7)
    torque = crank_torque(
        kin, kin.crank_from_tilt(np.array([-REQ.tilt_limit, REQ.tilt_limit])), 120.0, 0.5
    )
    np.testing.assert_allclose(design.crank_torque, torque, rtol=1e-12)
    # gravity power at a steady tilt rate: m·g·dy_com/dt, from the trajectory itself
    dt = 1e-4
    t = np.arange(-REQ.tilt_limit, REQ.tilt_limit, REQ.tilt_rate * dt) / REQ.tilt_rate
    moving = kin.forward(kin.crank_from_tilt(REQ.tilt_rate * t))
    y_com = moving.rod_centre[:, 1] + REQ.com_height * np.cos(moving.tilt)
    power = REQ.payload_mass * STANDARD_GRAVITY * np.gradient(y_com, dt)
    assert design.motor_power == pytest.approx(float(np.max(np.abs(power[1:-1]))), rel=1e-3)


def test_design_table_rows_close_the_loop_and_span_the_tilt_range():
    design = evaluate(geometry_from_variables(0.1, 0.922, 1.09, 'below', 1.22), REQ)
    rows = design_table(design, REQ.tilt_limit, 41)
    assert len(rows) == 41
    np.testing.assert_allclose(
        [r['tilt'] for r in rows], np.linspace(-REQ.tilt_limit, REQ.tilt_limit, 41), atol=1e-15
    )
    assert max(loop_error(design.geometry, row) for row in rows) < 1e-9


def test_requirements_are_checked():
    for bad in (
        {'head_radius': 0.0},
        {'tilt_limit': math.nan},
        {'min_link': 3.0},
        {'min_transmission': 2.0},
        {'samples': 2},
    ):
        with pytest.raises(ValueError):
            Requirements(**bad)


# --------------------------------------------------------------------------- the search
def test_chosen_design_meets_r_and_alpha(result):
    design = result.design
    assert design.head_deviation <= REQ.head_radius
    assert design.geometry.assembly == 'below'
    assert design.geometry.input_crank == design.geometry.output_crank
    g = design.geometry
    for length in (g.ground_link, g.input_crank, g.coupler):
        assert REQ.min_link - 1e-12 <= length <= REQ.max_link
        assert round(length * 1000, 6).is_integer()  # rounded to 1 mm
    assert design.min_transmission >= REQ.min_transmission
    kin = PlatformKinematics(g)
    lo, hi = kin.crank_limits(REQ.tilt_limit)
    assert float(np.max(kin.head_deviation(np.linspace(lo, hi, 20_001)))) <= REQ.head_radius


def test_no_random_design_is_more_compact_and_meets_r(result):
    # Few tilt samples under-estimate a design's deviation, so more random designs pass
    # as meeting r: that only makes the check stricter.
    rng = np.random.default_rng(5)
    tilt = np.linspace(-REQ.tilt_limit, REQ.tilt_limit, 21)
    best = result.design.envelope_area
    near = rng.uniform([REQ.min_link, 0.3, 0.8], [0.4, REQ.max_link, 1.6], (40_000, 3))
    for assembly in ('above', 'below'):
        variables = rng.uniform(REQ.min_link, REQ.max_link, (60_000, 3))
        if assembly == 'below':  # and densely where the compact hanging designs are
            variables = np.concatenate([variables, near])
        scores = _batch_scores(_batch(*variables.T, assembly, 1.22, tilt), 1.22)
        crank = np.hypot(variables[:, 2], (variables[:, 1] - variables[:, 0]) / 2)
        ok = (
            scores['valid']
            & (scores['deviation'] <= REQ.head_radius)
            & (scores['transmission'] >= REQ.min_transmission)
            & (crank <= REQ.max_link)
        )
        if assembly == 'above':
            assert not np.any(ok)
            continue
        assert np.any(ok)
        area = scores['width'][ok] * scores['height'][ok]
        assert float(np.min(area)) >= best * (1.0 - 1e-3)


def test_pareto_fronts_trade_envelope_for_deviation(result):
    for assembly, front in result.pareto.items():
        assert len(front) >= 3, assembly
        deviation = [d.head_deviation for d in front]
        area = [d.envelope_area for d in front]
        assert deviation == sorted(deviation)
        assert all(b < a for a, b in itertools.pairwise(area))
    # the hanging assembly is stiller at every size; the other cannot reach r at all
    above, below = result.pareto['above'], result.pareto['below']
    assert min(d.head_deviation for d in above) > 5 * REQ.head_radius
    assert min(d.head_deviation for d in below) < REQ.head_radius
    # Both fronts are sampled at the same budgets ε, and a point sits on its budget: its
    # deviation is ε·(1 - 1e-4) whichever the assembly, so an 'above' and a 'below' point
    # of one ε tie but for the last bits, which the CPU and BLAS decide (SLSQP calls BLAS,
    # and OpenBLAS picks its kernels per CPU). "No more deviation" is therefore up to the
    # search's own slack on a budget, 1e-6 of it; the budgets lie ≥ 1/3 apart.
    for point in above:
        stiller = [d for d in below if d.head_deviation <= point.head_deviation * (1 + 1e-6)]
        assert stiller, point.head_deviation
        assert min(d.envelope_area for d in stiller) < point.envelope_area, point.head_deviation


def test_impossible_requirements_raise_a_clear_error():
    with pytest.raises(AssemblyError, match='no linkage'):
        synthesise(replace(REQ, max_link=1.0), assemblies=('above',))


def test_rounding_keeps_the_requirement():
    design = evaluate(geometry_from_variables(0.1, 0.92213, 1.0897, 'below', 1.22), REQ)
    rounded = round_design(design, replace(REQ, head_radius=0.0102), 0.001)
    assert rounded is not design and rounded.head_deviation <= 0.0102
    assert round(rounded.geometry.coupler * 1000, 6).is_integer()
    assert round_design(design, REQ, 0.0) is design


# --------------------------------------------------------------------------- shipped + CLI
def loop_error(geometry: LinkageGeometry, row: dict) -> float:
    """Loop closure (m) of one table row from the geometry alone, pivots derived here."""
    l0, l1, l2, l3 = (
        geometry.ground_link,
        geometry.input_crank,
        geometry.coupler,
        geometry.output_crank,
    )
    assert l1 == l3
    side = 1.0 if geometry.assembly == 'above' else -1.0
    y0 = -side * math.sqrt(l1**2 - ((l2 - l0) / 2) ** 2)
    a, d = np.array([-l0 / 2, y0]), np.array([l0 / 2, y0])
    b = a + l1 * np.array([math.cos(row['crank']), math.sin(row['crank'])])
    s, h = np.array(row['rod_centre']), np.array(row['head'])
    c = 2 * s - b
    coupler = c - b
    normal = np.array([-coupler[1], coupler[0]]) / l2
    return max(
        abs(np.linalg.norm(coupler) - l2),
        abs(np.linalg.norm(c - d) - l3),
        float(np.linalg.norm(h - (s + geometry.head_height * normal))),
        abs(math.atan2(coupler[1], coupler[0]) + row['tilt']),
    )


def test_shipped_geometry_is_the_synthesised_design(result):
    shipped = LinkageGeometry.from_parameters(load_parameters())
    assert shipped == result.design.geometry


def test_cli_json_plot_and_params(tmp_path):
    png, yaml_path = tmp_path / 'plots' / 'linkage.png', tmp_path / 'out' / 'platform.yaml'
    done = subprocess.run(
        [str(SPHEROPLAT), 'synth', '--json', '--plot', str(png), '--write-params', str(yaml_path)],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)  # exactly one JSON object
    geometry = LinkageGeometry(**out['geometry'])
    assert out['head_deviation_m'] <= 0.010
    assert out['tilt_limit_rad'] == pytest.approx(math.radians(20.0))
    table = out['table']
    assert len(table) >= 41
    np.testing.assert_allclose(
        [r['tilt'] for r in table],
        np.linspace(-out['tilt_limit_rad'], out['tilt_limit_rad'], len(table)),
        atol=1e-12,
    )
    assert max(loop_error(geometry, row) for row in table) < 1e-9
    deviation = [math.hypot(r['head'][0], r['head'][1] - geometry.head_height) for r in table]
    assert max(deviation) <= out['head_deviation_m'] + 1e-12
    for key in ('assembly', 'envelope_m', 'crank_torque_nm', 'pareto'):
        assert key in out
    assert set(out['pareto']) == {'above', 'below'}
    assert geometry == LinkageGeometry.from_parameters(load_parameters())
    # the params file is a ROS 2 parameters file that rebuilds the same geometry
    params = load_parameters(yaml_path)
    assert LinkageGeometry.from_parameters(params) == geometry
    assert params['limits.tilt'] == out['tilt_limit_rad']
    assert params['limits.head_radius'] == pytest.approx(0.010)
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_cli_report_and_a_clear_failure():
    done = subprocess.run(
        [str(SPHEROPLAT), 'synth', '--assembly', 'above'],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 1
    assert 'no linkage' in done.stderr and 'stillest found' in done.stderr


def test_readable_report_names_the_design_and_the_front(result):
    from spheroplat_ros.cli.synth import report

    text = report(result)
    g = result.design.geometry
    assert f'l0 = {g.ground_link:.4f} m' in text and f'l2 = {g.coupler:.4f} m' in text
    assert f'{result.design.head_deviation * 1e3:.3f} mm' in text
    assert 'Pareto front' in text and text.count('\n  below ') >= 3

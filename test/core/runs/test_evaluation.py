"""The evaluation's pieces against cases with a known answer."""

import dataclasses
import math

import numpy as np
import pytest

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.cueing.washout import ClassicalWashout, CueingConfig
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.physics import STANDARD_GRAVITY
from spheroplat_ros.core.runs.evaluation import (
    CHANNELS,
    CueingRun,
    evaluate,
    evaluate_measured,
    head_motion,
    measured_run,
    score_channel,
    simulate,
)
from spheroplat_ros.core.runs.manoeuvres import VehicleMotion, braking_stop, demo_drive

PARAMS = load_parameters()
DT = 0.004


def _run(crank, yaw, crank_rate=None, yaw_rate=None):
    n = len(crank)
    zeros = np.zeros(n)
    return CueingRun(
        np.arange(n) * DT,
        np.asarray(yaw, float),
        zeros if yaw_rate is None else np.asarray(yaw_rate, float),
        zeros,
        np.asarray(crank, float),
        zeros if crank_rate is None else np.asarray(crank_rate, float),
        zeros,
        np.zeros(n, bool),
        0,
    )


def test_a_chair_held_tilted_back_feels_a_forward_force_of_g_sin_theta():
    washout = ClassicalWashout.from_parameters(PARAMS)
    theta = math.radians(-8.0)  # back
    crank = float(washout.kinematics.crank_from_tilt(theta))
    head = head_motion(washout, _run([crank] * 50, [0.3] * 50), 'heading')
    np.testing.assert_allclose(
        head.specific_force[10:-10],
        np.tile(
            [STANDARD_GRAVITY * math.sin(-theta), 0.0, STANDARD_GRAVITY * math.cos(theta)], (30, 1)
        ),
        atol=1e-9,
    )
    # spherical: the same tilt with the plane turned to ψ is felt toward ψ
    head = head_motion(washout, _run([crank] * 50, [math.pi / 2] * 50), 'spherical')
    np.testing.assert_allclose(
        head.specific_force[25, :2], [0.0, STANDARD_GRAVITY * math.sin(-theta)], atol=1e-9
    )


def test_turning_and_tilting_give_the_chair_frame_rates():
    washout = ClassicalWashout.from_parameters(PARAMS)
    n = 200
    theta = np.linspace(0.0, 0.1, n)  # forward at 0.1 rad per 0.8 s
    crank = washout.kinematics.crank_from_tilt(theta)
    gain, _ = washout.kinematics.tilt_derivatives(crank)
    theta_rate = 0.1 / ((n - 1) * DT)
    run = _run(crank, np.zeros(n), crank_rate=theta_rate / gain, yaw_rate=np.full(n, 0.2))
    head = head_motion(washout, run, 'heading')
    np.testing.assert_allclose(head.angular_velocity[:, 1], theta_rate, rtol=1e-9)
    np.testing.assert_allclose(head.angular_velocity[:, 2], 0.2 * np.cos(theta), rtol=1e-9)
    np.testing.assert_allclose(head.angular_velocity[:, 0], -0.2 * np.sin(theta), atol=1e-12)


def test_scores_of_a_perfect_a_delayed_and_a_wrong_way_platform():
    t = np.arange(0.0, 20.0, DT)
    vehicle = np.sin(2 * math.pi * 0.2 * t)
    perfect = score_channel(vehicle, vehicle.copy(), 0.06, DT)
    assert perfect['rms_error'] == 0.0 and perfect['correlation'] == pytest.approx(1.0)
    assert perfect['delay_s'] == 0.0 and perfect['false_cues'] == 0
    # a delay, on a smooth random signal (a sine's delay is ambiguous by its period)
    rng = np.random.default_rng(3)
    smooth = np.convolve(rng.normal(size=t.size + 400), np.hanning(400), 'valid')[: t.size + 75]
    late = score_channel(smooth[75:], smooth[:-75], 0.06, DT)
    assert late['delay_s'] == pytest.approx(75 * DT, abs=1e-9)
    early = score_channel(smooth[:-75], smooth[75:], 0.06, DT)
    assert early['delay_s'] == pytest.approx(-75 * DT, abs=1e-9)
    wrong = score_channel(vehicle, -0.5 * vehicle, 0.15, DT)
    assert wrong['correlation'] == pytest.approx(-1.0)
    assert wrong['false_cues'] == 8  # each half period above 0.15 with the wrong sign
    assert wrong['false_cue_s'] == pytest.approx(
        20.0 * (1 - 2 / math.pi * math.asin(0.3)), rel=0.01
    )
    # the same with a threshold so low that the gaps at the zero crossings are shorter
    # than 0.2 s: chatter, one episode
    assert score_channel(vehicle, -0.5 * vehicle, 0.06, DT)['false_cues'] == 1
    silent = score_channel(vehicle, np.zeros_like(vehicle), 0.06, DT)
    assert silent['correlation'] is None and silent['normalised_rms_error'] == pytest.approx(1.0)


def test_evaluating_a_vehicle_at_rest_finds_nothing_to_render(tmp_path):
    t = np.arange(0.0, 5.0, 0.01)
    still = VehicleMotion(
        'still',
        'standing',
        t,
        np.tile([0.0, 0.0, STANDARD_GRAVITY], (t.size, 1)),
        np.zeros((t.size, 3)),
    )
    s = evaluate(PARAMS, still).summary
    assert s['within_workspace'] and s['false_cues'] == 0
    assert s['workspace']['max_tilt_deg'] < 1e-9 and s['workspace']['max_yaw_deg'] < 1e-9
    for channel in s['channels'].values():
        assert channel['rms_error'] < 1e-6


def test_braking_evaluation_correlates():
    e = evaluate(PARAMS, braking_stop())
    c = e.summary['channels']['specific_force_x']
    assert c['correlation'] > 0.4 and 0.5 < c['delay_s'] < 5.0  # the tilt rate's lag
    assert e.summary['within_workspace']
    # a larger tilt rate limit renders the onset sooner: less delay, less error
    faster = dataclasses.replace(
        CueingConfig.from_parameters(PARAMS), tilt_rate_limit=math.radians(6.0)
    )
    f = evaluate(PARAMS, braking_stop(), faster).summary['channels']['specific_force_x']
    assert f['delay_s'] < c['delay_s'] and f['rms_error'] < c['rms_error']


@pytest.mark.parametrize('make_motion', [braking_stop, demo_drive])
def test_the_setpoints_scored_as_measured_joints_give_the_simulated_scores(make_motion):
    # Ground truth: the cueing's own setpoints, quantised to encoder counts as a drive
    # reports them and sampled at 4 ms, fed through the measured path (interpolation,
    # Savitzky-Golay, head motion) score as the simulation does.
    motion = make_motion()
    simulated = evaluate(PARAMS, motion).summary['channels']
    run = simulate(ClassicalWashout.from_parameters(PARAMS), motion)
    counts = {}
    for joint, angle in (('yaw', run.yaw), ('crank', run.crank)):
        scaling = JointScaling.from_parameters(PARAMS, joint)
        counts[joint] = scaling.to_rad_array(np.array([scaling.to_counts(a) for a in angle]))
    measured = evaluate_measured(PARAMS, motion, run.time, counts['yaw'], counts['crank'])[
        'channels'
    ]
    assert set(measured) == set(CHANNELS)
    for name, want in simulated.items():
        got = measured[name]
        assert got['false_cues'] == want['false_cues'], name
        assert got['rms_error'] == pytest.approx(want['rms_error'], rel=0.01, abs=1e-4), name
        if want['correlation'] is None:
            assert got['correlation'] is None, name
        else:
            assert got['correlation'] == pytest.approx(want['correlation'], abs=1e-3), name
            assert abs(got['delay_s'] - want['delay_s']) <= 2 * DT + 1e-9, name


def test_a_measured_run_is_smooth_and_on_the_grid():
    # One-count steps of a slow ramp: the fit gives the ramp's rate, not the steps'.
    scaling = JointScaling.from_parameters(PARAMS, 'crank')
    t = np.arange(0.0, 2.0, DT) + 0.0013  # the drives' own sample times
    crank = scaling.to_rad_array(np.array([scaling.to_counts(0.01 * x) for x in t]))
    run = measured_run(t, np.zeros_like(t), crank, DT)
    assert np.allclose(run.time / DT, np.round(run.time / DT))
    assert run.time[0] >= t[0] and run.time[-1] <= t[-1]
    np.testing.assert_allclose(run.crank_rate[10:-10], 0.01, rtol=0.02)
    assert np.max(np.abs(run.crank_acceleration[10:-10])) < 0.05
    with pytest.raises(ValueError, match='smoothing window'):
        measured_run(t[:10], np.zeros(10), crank[:10], DT)

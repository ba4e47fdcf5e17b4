"""The classical washout: the Done-when claims and safety properties for any input."""

import dataclasses
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.cueing.parameters import CUEING_PARAMETERS
from spheroplat_ros.core.cueing.washout import (
    ClassicalWashout,
    CueingConfig,
    CueingError,
    TiltToCrank,
    VehicleSample,
)
from spheroplat_ros.core.physics import STANDARD_GRAVITY

G = STANDARD_GRAVITY  # m/s²
PARAMS = load_parameters()
DEFAULTS = CueingConfig.from_parameters(PARAMS)
AT_REST = (0.0, 0.0, G)
STILL = (0.0, 0.0, 0.0)


def washout(**changes):
    config = dataclasses.replace(DEFAULTS, **changes)
    params = dict(PARAMS)
    return ClassicalWashout.from_parameters(params, config)


def drive(w, samples, duration, start=0.0):
    """Step ``w`` at its output rate over ``duration`` s; ``samples(t)`` gives the input
    at t (or None: no message); 50 Hz input. Returns (times, outputs)."""
    dt = w.config.dt
    n = round(duration / dt)
    out, times = [], []
    next_input = start
    for k in range(n):
        t = start + k * dt
        if t >= next_input - 1e-12:
            sample = samples(t)
            if sample is not None:
                w.submit(VehicleSample(t, *sample))
            next_input += 0.02
        out.append(w.step(t))
        times.append(t)
    return np.array(times), out


def tilts(w, outputs):
    return np.asarray(w.kinematics.tilt(np.array([o.crank.position for o in outputs])))


def test_the_configuration_comes_from_the_parameters_file_alone():
    assert CueingConfig.defaults() == DEFAULTS  # the shipped platform.yaml
    for spec in CUEING_PARAMETERS:
        incomplete = {name: value for name, value in PARAMS.items() if name != spec.name}
        with pytest.raises(CueingError, match=re.escape(f'missing parameter {spec.name}')):
            CueingConfig.from_parameters(incomplete)


@pytest.mark.parametrize('rate', [250.0, 1000.0])
def test_sustained_forward_force_tilts_back_at_the_rate_limit_and_returns(rate):
    w = washout(output_rate=rate)
    gain = w.config.tilt.gain
    target = -math.asin(gain * 2.0 / G)  # back: a forward force, θ < 0
    times, out = drive(w, lambda t: ((2.0, 0.0, G), STILL) if t < 10.0 else None, 16.0)
    theta = tilts(w, out)
    dt = w.config.dt
    rate_limit = w.config.tilt_rate_limit
    held = times < 10.0
    assert theta[held][-1] == pytest.approx(target, abs=1e-4)
    assert np.all(theta[held] <= 1e-9) and np.all(theta[held] >= target - 1e-4)  # no overshoot
    assert np.max(np.abs(np.diff(theta))) / dt <= rate_limit * (1 + 1e-6)
    # it takes the rate limit's time, not much more: the limiter runs at the limit
    reached = times[np.argmax(theta <= 0.99 * target)]
    assert reached < abs(target) / rate_limit + 1.5
    # the input stops: stale after 0.2 s, back to neutral within the limits
    assert out[-1].stale
    assert theta[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(theta[~held] <= 1e-6)  # no overshoot past neutral (1 µrad: rounding)


def test_stale_returns_to_neutral_smoothly_and_resumes_smoothly():
    w = washout()
    gap = (6.0, 20.0)

    def source(t):
        if gap[0] <= t < gap[1]:
            return None
        return (2.0, 0.0, G), (0.0, 0.0, 0.15)

    times, out = drive(w, source, 30.0)
    theta = tilts(w, out)
    yaw = np.array([o.yaw.position for o in out])
    stale = np.array([o.stale for o in out])
    assert not stale[times < gap[0]].any()
    assert stale[(times > gap[0] + 0.25) & (times < gap[1])].all()
    assert not stale[times > gap[1] + 0.05].any()
    # the turntable had turned with the vehicle; back at neutral before the input returns
    assert yaw[np.searchsorted(times, gap[0]) - 1] > 0.3
    assert abs(theta[np.searchsorted(times, gap[1]) - 1]) < 1e-6
    assert abs(yaw[np.searchsorted(times, gap[1]) - 1]) < 1e-6
    # the return to neutral stays below the return rates (C¹ fades, no step)
    returning = (times > gap[0]) & (times < gap[1])
    dt = w.config.dt
    assert np.max(np.abs(np.diff(yaw[returning]))) / dt <= w.config.stale_yaw_rate
    # resumed toward the same tilt as before, at no more than the rate limit
    assert theta[-1] == pytest.approx(theta[np.searchsorted(times, gap[0]) - 1], abs=1e-3)
    assert np.max(np.abs(np.diff(theta))) / dt <= w.config.tilt_rate_limit * (1 + 1e-6)
    _assert_envelope(w, out)


def test_a_left_turn_turns_the_turntable_left_then_washes_out():
    w = washout()
    times, out = drive(w, lambda t: (AT_REST, (0.0, 0.0, 0.3 if t >= 1.0 else 0.0)), 300.0)
    yaw = np.array([o.yaw.position for o in out])
    assert yaw[np.searchsorted(times, 3.0)] > 0.4  # left: positive about z up
    assert np.max(yaw) < w.limits['yaw'].range.upper  # squeezed, never at the end stop
    assert abs(yaw[-1]) < 0.02  # washed back under the sustained turn


def test_braking_tilts_forward_and_lateral_force_is_not_rendered_in_heading_mode():
    w = washout()
    _, out = drive(w, lambda t: ((-3.0, 2.5, G), STILL) if t >= 1.0 else (AT_REST, STILL), 12.0)
    assert tilts(w, out)[-1] > math.radians(5.0)  # nose down: gravity pulls forward
    assert max(abs(o.yaw.position) for o in out) == 0.0  # no yaw from a lateral force


def test_refused_samples_never_reach_a_setpoint():
    good = washout()
    spoiled = washout()
    bad_values = [
        ((math.nan, 0.0, G), STILL),
        ((math.inf, 0.0, G), STILL),
        ((60.0, 0.0, G), STILL),
        (AT_REST, (0.0, 0.0, 25.0)),
        (AT_REST, (math.nan, 0.0, 0.0)),
    ]
    reasons = []
    for k in range(1500):
        t = k * 0.004
        sample = VehicleSample(t, (1.5 * math.sin(t), 0.0, G), (0.0, 0.0, 0.2 * math.cos(t)))
        if k % 5 == 0:
            good.submit(sample)
            spoiled.submit(sample)
        if k % 7 == 3:
            reason = spoiled.submit(VehicleSample(t, *bad_values[k % len(bad_values)]))
            assert reason is not None
            reasons.append(reason)
        a, b = good.step(t), spoiled.step(t)
        assert a == b
    assert spoiled.refused == len(reasons)
    assert any('not finite' in r for r in reasons) and any('exceeds' in r for r in reasons)


def test_inverse_kinematics_table_matches_the_closed_form():
    w = washout()
    table = TiltToCrank(w.kinematics, w.tilt_limit)
    tilt = np.linspace(-w.tilt_limit, w.tilt_limit, 3001)[1:-1]
    exact = w.kinematics.crank_from_tilt(tilt)
    approx = np.array([table(float(t))[0] for t in tilt])
    assert np.max(np.abs(approx - exact)) < 1e-9
    gain, _ = w.kinematics.tilt_derivatives(exact)
    slope = np.array([table(float(t))[1] for t in tilt])
    np.testing.assert_allclose(slope, 1.0 / gain, rtol=1e-6)


def test_spherical_mode_turns_the_plane_toward_a_lateral_force_below_the_yaw_threshold():
    w = washout(mode='spherical')
    _, out = drive(w, lambda t: ((0.0, 2.0, G), STILL) if t >= 1.0 else (AT_REST, STILL), 90.0)
    yaw = np.array([o.yaw.position for o in out])
    theta = tilts(w, out)
    dt = w.config.dt
    assert np.max(np.abs(np.diff(yaw))) / dt <= w.config.spherical_yaw_rate_limit * (1 + 1e-9)
    # the plane ends along ±y: tilting back toward +y (ψ = +90°) or forward at ψ = -90°
    assert abs(abs(yaw[-1]) - math.pi / 2) < 0.02
    rendered = -G * math.sin(theta[-1]) * np.array([math.cos(yaw[-1]), math.sin(yaw[-1])])
    np.testing.assert_allclose(rendered, [0.0, w.config.tilt.gain * 2.0], atol=0.02)
    _assert_envelope(w, out)


def test_reconfiguring_the_gain_at_run_time_moves_smoothly_to_the_new_tilt():
    w = washout()
    _, out = drive(w, lambda t: ((2.0, 0.0, G), STILL), 8.0)
    before = out[-1]
    w.reconfigure(dataclasses.replace(w.config, tilt=dataclasses.replace(w.config.tilt, gain=0.3)))
    _, after = drive(w, lambda t: ((2.0, 0.0, G), STILL), 8.0, start=8.0)
    _assert_envelope(w, [before, *after])
    assert tilts(w, after)[-1] == pytest.approx(-math.asin(0.3 * 2.0 / G), abs=1e-4)
    with pytest.raises(CueingError):
        w.reconfigure(dataclasses.replace(w.config, mode='spherical'))


def test_spherical_limits_beyond_the_turntable_are_refused():
    slow = {**PARAMS, 'limits.yaw_velocity': 0.01}
    with pytest.raises(CueingError, match='yaw_rate_limit'):
        ClassicalWashout.from_parameters(slow)


def test_out_of_range_parameters_are_refused_with_a_reason():
    for name, value in [
        ('cueing.tilt_rate_limit', -1.0),
        ('cueing.mode', 'sideways'),
        ('cueing.tilt.order', 3),
        ('cueing.yaw.gain', math.nan),
        ('cueing.output_rate', 'fast'),
    ]:
        with pytest.raises(CueingError, match=name.split('.')[-1]):
            CueingConfig.from_parameters({**PARAMS, name: value})


def _assert_envelope(w, outputs):
    """Setpoints finite, inside the joint limits, speed and acceleration bounded, no step."""
    dt = w.config.dt
    for joint in ('yaw', 'crank'):
        lim = w.limits[joint]
        pos = np.array([getattr(o, joint).position for o in outputs])
        vel = np.array([getattr(o, joint).velocity for o in outputs])
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
        if not lim.range.continuous:
            assert np.all(pos >= lim.range.lower - 1e-12)
            assert np.all(pos <= lim.range.upper + 1e-12)
        assert np.all(np.abs(vel) <= lim.max_velocity + 1e-12)
        assert np.all(np.abs(np.diff(vel)) <= lim.max_acceleration * dt + 1e-12)
        # no step: each period the position moves by the new velocity times dt
        np.testing.assert_allclose(np.diff(pos), vel[1:] * dt, atol=1e-12)
    theta = tilts(w, outputs)
    assert np.all(np.abs(theta) <= w.tilt_limit + 1e-12)


# ---------------------------------------------------------------- property-based
finite = st.floats(-60.0, 60.0)
weird = st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e12, 49.9, -49.9])
component = st.one_of(finite, finite, finite, weird)
vector = st.tuples(component, component, component)
event = st.tuples(
    st.floats(0.0005, 0.6),  # gap before this sample, s: irregular rates and dropouts
    vector,
    st.one_of(st.none(), st.tuples(*[st.one_of(st.floats(-25.0, 25.0), weird)] * 3)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(event, min_size=1, max_size=40),
    st.sampled_from(['heading', 'spherical']),
    st.booleans(),
    st.sampled_from([250.0, 1000.0]),
    st.sampled_from(['hold', 'linear']),
)
def test_any_input_gives_finite_setpoints_within_the_limits_and_no_step(
    events, mode, continuous, rate, interpolation
):
    params = {
        **PARAMS,
        'limits.yaw_continuous': continuous,
        'limits.yaw_min': -1.0,
        'limits.yaw_max': 1.0,
    }
    config = dataclasses.replace(
        DEFAULTS, mode=mode, output_rate=rate, interpolation=interpolation
    )
    w = ClassicalWashout.from_parameters(params, config)
    dt = w.config.dt
    t = 0.0
    outputs = [w.step(0.0)]
    for gap, force, rates in events:
        arrival = t + gap
        while t + dt <= arrival:
            t += dt
            outputs.append(w.step(t))
        w.submit(VehicleSample(arrival, force, rates))
    for _ in range(round(0.5 / dt)):
        t += dt
        outputs.append(w.step(t))
    _assert_envelope(w, outputs)

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.motion.limits import (
    JointRange,
    LimitsError,
    MotionLimiter,
    braking_speed,
    platform_limits,
    soft_saturate,
)

DT = 0.004
VMAX = 0.8
AMAX = 3.0

targets = st.one_of(
    st.floats(-10.0, 10.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300]),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(targets, st.integers(1, 200)), min_size=1, max_size=12), st.booleans())
def test_limiter_never_leaves_its_envelope(script, continuous):
    rng = JointRange(continuous=True) if continuous else JointRange(-0.5, 0.7)
    limiter = MotionLimiter(rng, VMAX, AMAX)
    previous = limiter.state
    for target, cycles in script:
        for _ in range(cycles):
            motion = limiter.step(target, DT)
            assert math.isfinite(motion.position) and math.isfinite(motion.velocity)
            assert rng.contains(motion.position)
            assert abs(motion.velocity) <= VMAX + 1e-12
            assert abs(motion.velocity - previous.velocity) <= AMAX * DT + 1e-12
            # no step: the position moves by exactly velocity·dt (or stops at the range)
            assert abs(motion.position - previous.position) <= VMAX * DT + 1e-12
            previous = motion


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-8.0, 8.0), st.integers(1, 120)), min_size=1, max_size=10),
    st.sampled_from([0.001, 0.004, 0.01]),
)
def test_positions_alone_imply_no_more_than_the_limits(script, dt):
    # What a drive sees is the position stream: its second difference is the acceleration,
    # also on the cycle that lands on a range end.
    limiter = MotionLimiter(JointRange(-0.797, 0.657), 1.0, 4.0)
    positions = [limiter.state.position, limiter.state.position]
    for target, cycles in script:
        positions += [limiter.step(target, dt).position for _ in range(cycles)]
    x = np.array(positions)
    assert np.all(np.abs(np.diff(x)) <= 1.0 * dt * (1 + 1e-9))
    assert np.all(np.abs(np.diff(x, 2)) <= 4.0 * dt**2 * (1 + 1e-9) + 1e-15)


def test_approach_from_rest_never_passes_the_target():
    for target in (0.3, 1e-4, 0.6569, -0.5):
        limiter = MotionLimiter(JointRange(-0.797, 0.657), 1.0, 4.0)
        path = [limiter.step(target, 0.004).position for _ in range(600)]
        if target > 0:
            assert max(path) <= target + 1e-15
        else:
            assert min(path) >= target - 1e-15
        assert path[-1] == pytest.approx(target, abs=1e-12)


def test_limiter_reaches_a_reachable_target_and_stops():
    limiter = MotionLimiter(JointRange(-1.0, 1.0), VMAX, AMAX)
    for _ in range(1000):
        motion = limiter.step(0.3, DT)
    assert motion.position == pytest.approx(0.3, abs=1e-9)
    assert motion.velocity == pytest.approx(0.0, abs=1e-9)


def test_limiter_takes_the_time_optimal_time():
    # bang-bang over 0.3 rad at 3 rad/s² without hitting 0.8 rad/s: t = 2·sqrt(d/a)
    limiter = MotionLimiter(JointRange(-1.0, 1.0), VMAX, AMAX)
    steps = 0
    while abs(limiter.state.position - 0.3) > 1e-6 or abs(limiter.state.velocity) > 1e-6:
        limiter.step(0.3, DT)
        steps += 1
    assert steps * DT == pytest.approx(2.0 * math.sqrt(0.3 / AMAX), rel=0.05)


def test_limiter_follows_a_feasible_moving_target_without_lag():
    limiter = MotionLimiter(JointRange(-1.0, 1.0), VMAX, AMAX)
    t = np.arange(0, 4, DT)
    w = 1.0
    target = 0.3 * np.sin(w * t)
    rate = 0.3 * w * np.cos(w * t)
    errors = []
    for k in range(len(t)):
        motion = limiter.step(float(target[k]), DT, float(rate[k]))
        errors.append(motion.position - target[k])
    assert max(abs(e) for e in errors[500:]) < 2e-3


def test_continuous_joint_takes_the_short_way_round():
    limiter = MotionLimiter(JointRange(continuous=True), VMAX, AMAX, initial=3.0)
    motion = limiter.step(-3.0, DT)
    assert motion.velocity > 0.0  # -3.0 is 0.28 rad ahead through +π


def test_nan_target_brakes_to_a_stop_where_it_is():
    limiter = MotionLimiter(JointRange(-1.0, 1.0), VMAX, AMAX)
    for _ in range(50):
        limiter.step(1.0, DT)
    moving = limiter.state
    assert moving.velocity > 0
    for _ in range(200):
        motion = limiter.step(math.nan, DT)
    assert motion.velocity == pytest.approx(0.0, abs=1e-12)
    assert motion.position > moving.position


def test_braking_speed_is_exact_for_the_integrator():
    d = 0.2
    v = braking_speed(d, AMAX, DT)
    x = 0.0
    while v > 0:
        v = max(v - AMAX * DT, 0.0)
        x += v * DT
    assert x <= d + 1e-12
    assert braking_speed(0.0, AMAX, DT) == 0.0


@given(st.floats(-1e6, 1e6))
def test_soft_saturate_is_bounded_monotone_and_identity_below_knee(x):
    y = soft_saturate(x, 2.0, knee=0.75)
    assert abs(y) <= 2.0
    if abs(x) <= 1.5:
        assert y == x
    assert soft_saturate(x + 1e-3, 2.0, knee=0.75) >= y


def test_soft_saturate_slope_is_continuous_at_the_knee():
    eps = 1e-6
    below = (soft_saturate(1.5, 2.0, 0.75) - soft_saturate(1.5 - eps, 2.0, 0.75)) / eps
    above = (soft_saturate(1.5 + eps, 2.0, 0.75) - soft_saturate(1.5, 2.0, 0.75)) / eps
    assert below == pytest.approx(1.0) and above == pytest.approx(1.0, abs=1e-5)


def test_platform_limits_from_the_shipped_parameters():
    params = load_parameters()
    kin = PlatformKinematics(LinkageGeometry.from_parameters(params))
    limits = platform_limits(params, kin)
    lo, hi = limits['crank'].range.lower, limits['crank'].range.upper
    tilts = kin.tilt(np.array([lo, hi]))
    assert np.max(np.abs(tilts)) == pytest.approx(params['limits.tilt'], abs=1e-12)
    assert lo < 0.0 < hi


def test_bad_limits_are_refused():
    with pytest.raises(LimitsError):
        JointRange(1.0, -1.0)
    with pytest.raises(LimitsError):
        MotionLimiter(JointRange(-1.0, 1.0), -1.0, AMAX)
    with pytest.raises(LimitsError):
        MotionLimiter(JointRange(-1.0, 1.0), VMAX, AMAX).step(0.0, 0.0)

"""The simulated drive's physics alone (core/sim/motor.py): no bus, no CiA 402 state.

Each test drives :class:`Motor` step by step as the drive does and compares it with what
the model's equations say: the steady following error of a constant velocity, the
velocity and torque limits, the brake's stopping distance, settling on a target, and the
linear interpolation of the CSP demand.
"""

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spheroplat_ros.core.sim.motor import (
    REST_POSITION,
    DemandSegment,
    Motor,
    MotorModel,
)

MODEL = MotorModel(max_velocity=2.0e6, max_acceleration=8.0e6)  # counts/s, counts/s²
DT = MODEL.integration_step


def run(motor, demand, seconds):
    """Follow ``demand(t) -> (position, velocity)`` for ``seconds``; return the positions."""
    positions = []
    for k in range(round(seconds / DT)):
        motor.follow(*demand(k * DT), DT)
        positions.append(motor.position)
    return positions


@pytest.mark.parametrize('feedforward', [0.0, 0.5, 0.9, 1.0])
def test_a_constant_velocity_has_the_steady_following_error_of_the_model(feedforward):
    model = MotorModel(2.0e6, 8.0e6, velocity_feedforward=feedforward)
    velocity = 5.0e5  # counts/s, a quarter of the limit
    motor = Motor(model, 0.0)
    ramp_start = velocity / model.max_acceleration  # s: no acceleration step at the start
    run(motor, lambda t: (velocity * max(0.0, t - ramp_start), velocity), 1.0)
    error = velocity * (1.0 - ramp_start) - motor.position
    assert error == pytest.approx(
        (1 - feedforward) * velocity / model.position_gain, rel=1e-3, abs=1.0
    )
    assert motor.velocity == pytest.approx(velocity, rel=1e-6)


def test_a_big_step_is_followed_within_the_velocity_and_torque_limits():
    # A step the driver never sends: the saturated loop overshoots (a real following
    # error, which the drive's monitor trips on), but never beyond the motor's limits.
    motor = Motor(MODEL, 0.0)
    positions = run(motor, lambda _t: (1.0e6, 0.0), 1.5)
    speeds = [(b - a) / DT for a, b in itertools.pairwise([0.0, *positions])]
    assert max(map(abs, speeds)) <= MODEL.max_velocity * (1 + 1e-9)
    assert max(speeds) == pytest.approx(MODEL.max_velocity, rel=1e-3)  # it does reach it
    accelerations = [(b - a) / DT for a, b in itertools.pairwise([0.0, *speeds])]
    assert max(map(abs, accelerations)) <= MODEL.max_acceleration * (1 + 1e-9)


def test_a_small_step_settles_exactly_on_the_target_with_little_overshoot():
    # Unsaturated, the loop is a second-order system with a damping of 1/(2·sqrt(Kp·tau)),
    # 0.71 for the defaults: an overshoot of about 4 %, then it settles.
    motor = Motor(MODEL, 0.0)
    positions = run(motor, lambda _t: (100.0, 0.0), 0.5)
    assert 100.0 < max(positions) < 105.0
    assert (motor.position, motor.velocity) == (100.0, 0.0)
    assert motor.at_rest(100.0, 0.0)


def test_rest_is_still_on_a_standing_demand_within_the_rest_tolerance():
    motor = Motor(MODEL, 1000.0 - 0.5 * REST_POSITION)
    assert motor.at_rest(1000.0, 0.0)
    assert not motor.at_rest(1000.0, 1.0)  # a moving demand
    assert not motor.at_rest(1000.0 + 2 * REST_POSITION, 0.0)  # too far from it
    assert not Motor(MODEL, 1000.0, velocity=1.0).at_rest(1000.0, 0.0)  # moving


@settings(max_examples=50, deadline=None)
@given(
    velocity=st.floats(-2.0e6, 2.0e6).filter(lambda v: abs(v) > 1.0),
    deceleration=st.floats(1.0e6, 1.0e7),
)
def test_the_brake_stops_within_the_distance_of_its_deceleration(velocity, deceleration):
    motor = Motor(MODEL, 0.0, velocity)
    steps = 0
    while motor.velocity != 0.0:
        before = motor.velocity
        motor.brake(deceleration, DT)
        assert (
            math.copysign(1.0, motor.velocity) == math.copysign(1.0, before)
            or motor.velocity == 0.0
        )  # never turns back
        assert abs(before) - abs(motor.velocity) <= deceleration * DT * (1 + 1e-12)
        steps += 1
        assert steps < 10**6
    # Trapezoidal: exact for a constant deceleration but in the last, partial step.
    distance = velocity**2 / (2 * deceleration)  # counts
    assert abs(motor.position) == pytest.approx(distance, rel=1e-9, abs=deceleration * DT**2)
    assert math.copysign(1.0, motor.position) == math.copysign(1.0, velocity)  # forward


def test_the_demand_is_interpolated_linearly_over_the_period():
    segment = DemandSegment(t0=2.0, start=100.0, end=500.0, period=0.004)
    assert segment.at(1.999) == (100.0, 100000.0)  # before its start: at the start
    assert segment.at(2.0) == (100.0, 100000.0)
    assert segment.at(2.001) == pytest.approx((200.0, 100000.0))
    assert segment.at(2.004) == (500.0, 0.0)  # at its end: the target, standing
    assert DemandSegment(0.0, 1.0, 7.0, 0.0).at(0.0) == (7.0, 0.0)  # no period: a step


@pytest.mark.parametrize(
    'span, steps',
    [
        (0.004, (8, 0.0005)),
        (0.0041, (9, 0.0041 / 9)),
        (0.0001, (1, 0.0001)),
        (0.0005, (1, 0.0005)),
    ],
)
def test_a_time_span_is_split_into_steps_of_at_most_the_integration_step(span, steps):
    assert MODEL.steps(span) == steps


@pytest.mark.parametrize(
    'changes, message',
    [
        ({'max_velocity': 0.0}, 'max_velocity must be positive'),
        ({'max_acceleration': math.nan}, 'max_acceleration must be positive'),
        ({'position_gain': -1.0}, 'position_gain must be positive'),
        ({'velocity_feedforward': 1.5}, r'velocity_feedforward must be in \[0, 1\]'),
        ({'integration_step': 0.01}, 'must not exceed the time constant'),
    ],
)
def test_a_model_without_physical_sense_is_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        MotorModel(**{'max_velocity': 1e6, 'max_acceleration': 4e6, **changes})

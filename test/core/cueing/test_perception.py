"""Vestibular models against closed-form responses."""

import math

import numpy as np
import pytest
from scipy import signal

from spheroplat_ros.core.cueing.perception import (
    CANAL,
    OTOLITH,
    THRESHOLDS,
    perceived_angular_velocity,
    perceived_specific_force,
)
from spheroplat_ros.core.physics import STANDARD_GRAVITY

DT = 0.01


def test_otolith_step_response_matches_scipy_and_adapts_to_k():
    t = np.arange(0, 60, DT)
    f = np.zeros((t.size, 3))
    f[t >= 1.0, 0] = 1.0
    perceived = perceived_specific_force(f, DT)[:, 0]
    tf = OTOLITH.transfer_function()
    _, reference = signal.step(signal.lti(tf.numerator, tf.denominator), T=t[t >= 1.0] - 1.0)
    np.testing.assert_allclose(perceived[t >= 1.0][1:], reference[1:], atol=1e-6)
    assert perceived[-1] == pytest.approx(0.4, abs=0.01)  # K: adapted to a sustained force
    # mid-band gain K·τa/τL ≈ 0.99: onsets are perceived at about their size
    assert abs(tf.frequency_response([0.6])[0]) == pytest.approx(0.93, abs=0.05)


def test_canal_sees_a_step_of_rate_decay_with_the_cupula_time_constant():
    t = np.arange(0, 30, DT)
    w = np.zeros((t.size, 3))
    w[:, 2] = 1.0
    w[0, 2] = 0.0
    perceived = perceived_angular_velocity(w, DT)[:, 2]
    # closed form: y = (τA e^(-t/τ1) - τ1 e^(-t/τA)) / (τA - τ1) for a unit step at t = 0
    t1, ta = CANAL.cupula_time_constant, CANAL.adaptation_time_constant
    s = t[1:] - DT
    closed = (ta * np.exp(-s / t1) - t1 * np.exp(-s / ta)) / (ta - t1)
    np.testing.assert_allclose(perceived[1:], closed, atol=2e-3)
    assert perceived[-1] < 0.01  # a sustained rotation is no longer felt


def test_series_that_start_at_one_g_perceive_no_onset():
    f = np.tile([0.0, 0.0, STANDARD_GRAVITY], (500, 1))
    perceived = perceived_specific_force(f, DT)
    np.testing.assert_allclose(perceived[:, 2], 0.4 * STANDARD_GRAVITY, rtol=1e-12)


def test_thresholds_are_benson_values():
    assert math.degrees(THRESHOLDS['angular_velocity_x']) == pytest.approx(2.0)
    assert math.degrees(THRESHOLDS['angular_velocity_z']) == pytest.approx(1.5)
    assert THRESHOLDS['specific_force_x'] == pytest.approx(0.06)
    assert CANAL.cupula_time_constant == pytest.approx(5.7)

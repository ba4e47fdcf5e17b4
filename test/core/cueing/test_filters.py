"""The cueing filters' discretisation against scipy.signal's continuous responses."""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from spheroplat_ros.core.cueing.filters import FilterError, FilterSpec, TransferFunction
from spheroplat_ros.core.cueing.perception import CANAL, OTOLITH
from spheroplat_ros.core.cueing.washout import CueingConfig

DT = 0.004  # 250 Hz
NYQUIST = math.pi / DT

DEFAULTS = CueingConfig.defaults()
SPECS = {
    'tilt': DEFAULTS.tilt,
    'onset': DEFAULTS.onset,
    'pitch': DEFAULTS.pitch,
    'yaw': DEFAULTS.yaw,
    'lowpass1': FilterSpec('lowpass', 1, 3.0, gain=0.5),
    'highpass1': FilterSpec('highpass', 1, 0.7, gain=1.3),
    'underdamped': FilterSpec('lowpass', 2, 5.0, damping=0.3, gain=1.0),
}
TRANSFER = {name: spec.transfer_function() for name, spec in SPECS.items()}
TRANSFER['otolith'] = OTOLITH.transfer_function()
TRANSFER['canal'] = CANAL.transfer_function()


def _feedthrough(tf):
    """|H(∞)|: the direct path that a held input reaches without the half-period lag."""
    num, den = tf.numerator, tf.denominator
    return abs(num[0] / den[0]) if len(num) == len(den) else 0.0


def _band(tf, fraction):
    """Frequencies (rad/s) from 0.01 rad/s to ``fraction`` of Nyquist."""
    return np.geomspace(0.01, fraction * NYQUIST, 60)


@pytest.mark.parametrize('name', sorted(TRANSFER))
def test_zoh_matches_the_continuous_response_up_to_a_tenth_of_nyquist(name):
    tf = TRANSFER[name]
    w = _band(tf, 0.1)
    discrete = tf.discretise(DT, 'zoh')
    reference = tf.frequency_response(w)  # scipy.signal.freqs
    system = signal.dlti(
        discrete.a, discrete.b.reshape(-1, 1), discrete.c[:1], discrete.d[:1], dt=DT
    )  # scipy's own discrete response of them
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', signal.BadCoefficients)  # leading zero numerator
        _, h_scipy = signal.dfreqresp(system, w=w * DT)
    h = discrete.frequency_response(w)
    # (scipy goes through a polynomial form, ill-conditioned for the 80 s canal pole)
    np.testing.assert_allclose(h, h_scipy.ravel(), rtol=1e-6, atol=1e-9)
    # zero-order hold is first order in ωT: the held input lags by half a period (the
    # error scales with the response or, for high-passes, with their direct path)
    scale = np.maximum(np.abs(reference), 1e-3 * np.max(np.abs(reference)))
    bound = 0.6 * w * DT * np.maximum(np.abs(reference), _feedthrough(tf)) + 1e-3 * scale
    assert np.all(np.abs(h - reference) <= bound)


@pytest.mark.parametrize('name', sorted(SPECS))
def test_tustin_prewarped_is_exact_at_its_natural_frequency(name):
    spec = SPECS[name]
    tf = TRANSFER[name]
    w0 = spec.natural_frequency
    discrete = tf.discretise(DT, 'tustin', prewarp=w0)
    np.testing.assert_allclose(
        discrete.frequency_response([w0]), tf.frequency_response([w0]), rtol=1e-9
    )
    w = _band(tf, 0.1)
    _, h_freqz = signal.freqz(*discrete.coefficients(), worN=w * DT)
    reference = tf.frequency_response(w)
    scale = np.maximum(np.abs(reference), 1e-3 * np.max(np.abs(reference)))
    assert np.max(np.abs(h_freqz - reference) / scale) < 0.02


@pytest.mark.parametrize('name', ['tilt', 'onset', 'yaw', 'underdamped'])
def test_zoh_step_response_is_exact_at_the_samples(name):
    tf = TRANSFER[name]
    stepper = tf.discretise(DT).stepper()
    t = np.arange(2000) * DT
    # the continuous step response, by scipy (an independent solution)
    _, y_ref = signal.step(signal.lti(tf.numerator, tf.denominator), T=t)
    y = np.array([stepper.step(1.0)[0] for _ in t])
    np.testing.assert_allclose(y[1:], y_ref[1:], atol=1e-9)


@pytest.mark.parametrize('name', ['tilt', 'pitch', 'yaw', 'lowpass1'])
def test_rate_output_is_the_derivative_of_the_output(name):
    tf = TRANSFER[name]
    discrete = tf.discretise(DT)
    stepper = discrete.stepper()
    t = np.arange(3000) * DT
    u = np.sin(1.3 * t) + 0.5 * np.sin(4.0 * t)
    out = np.array([stepper.step(float(v)) for v in u])
    y, rate = out[:, 0], out[:, 1]
    # ẏ is the right-hand derivative at each sample (input u_k held over the period);
    # its left-hand limit at the next sample differs by C·B·(u_k+1 - u_k). Trapezoidal
    # integration of the two over each period must give the output's increment.
    jump = discrete.d[1] * np.diff(u)
    increment = 0.5 * DT * (rate[:-1] + rate[1:] - jump)
    np.testing.assert_allclose(np.diff(y), increment, atol=1e-6 * np.max(np.abs(y)))


@pytest.mark.parametrize('name', ['tilt', 'onset', 'highpass1', 'underdamped'])
def test_stepper_measured_sine_response_matches_freqs(name):
    tf = TRANSFER[name]
    discrete = tf.discretise(DT)
    stepper = discrete.stepper()
    for w in (0.5, 2.0, 8.0):
        t = np.arange(round(60.0 / DT)) * DT
        y = np.array([stepper.step(math.sin(w * tk))[0] for tk in t])
        tail = t > 40.0  # transients gone
        basis = np.stack([np.sin(w * t[tail]), np.cos(w * t[tail])], axis=1)
        (a, b), *_ = np.linalg.lstsq(basis, y[tail], rcond=None)
        measured = complex(a, b)  # y = Im(H e^{jwt}) for u = sin
        exact = complex(discrete.frequency_response([w])[0])
        assert abs(measured - exact) < 1e-6 * max(abs(exact), 1e-2)  # the stepper is exact
        continuous = complex(tf.frequency_response([w])[0])
        bound = 0.6 * w * DT * max(abs(continuous), _feedthrough(tf)) + 1e-3 * abs(continuous)
        assert abs(measured - continuous) <= bound
        stepper.reset()


def test_equilibrium_start_gives_no_kick_and_reset_to_output_holds():
    hp = TRANSFER['onset'].discretise(DT).stepper()
    hp.reset_to_equilibrium(2.0)
    assert hp.step(2.0)[0] == pytest.approx(0.0, abs=1e-12)
    lp = TRANSFER['tilt'].discretise(DT).stepper()
    lp.reset_to_output(0.9)
    y, rate = lp.step(0.9 / DEFAULTS.tilt.gain)
    assert y == pytest.approx(0.9) and rate == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    st.sampled_from(['lowpass', 'highpass']),
    st.integers(1, 2),
    st.floats(0.05, 50.0),
    st.floats(0.1, 3.0),
    st.floats(-2.0, 2.0),
)
def test_any_spec_discretises_to_a_stable_filter_with_the_right_dc_gain(kind, order, w, z, k):
    spec = FilterSpec(kind, order, w, z, k)
    discrete = spec.transfer_function().discretise(DT)
    assert np.all(np.abs(np.linalg.eigvals(discrete.a)) < 1.0)
    dc = discrete.frequency_response([1e-9])[0]
    assert dc == pytest.approx(k if kind == 'lowpass' else 0.0, abs=1e-6)


def test_bad_specs_are_refused():
    with pytest.raises(FilterError):
        FilterSpec('bandpass', 2, 1.0)  # type: ignore[arg-type]
    with pytest.raises(FilterError):
        FilterSpec('lowpass', 3, 1.0)
    with pytest.raises(FilterError):
        FilterSpec('lowpass', 2, -1.0)
    with pytest.raises(FilterError):
        FilterSpec('lowpass', 2, 1.0, integrate=True)
    with pytest.raises(FilterError):
        TransferFunction((1.0,), (1.0, -1.0))  # unstable
    with pytest.raises(FilterError):
        TransferFunction((1.0, 0.0, 0.0), (1.0, 1.0))  # improper
    with pytest.raises(FilterError):
        TRANSFER['tilt'].discretise(DT, 'tustin', prewarp=2 * NYQUIST)

"""Joint scaling: round trips, the spec'd formula, i32 range, parameters."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from spheroplat_ros.core.can.pdo import I32_MAX, I32_MIN
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling, ScalingError

scalings = st.builds(
    JointScaling,
    counts_per_rev=st.sampled_from([4096, 10000, 131072, 1 << 20]),
    gear_ratio=st.floats(1.0, 200.0),
    direction=st.sampled_from([1, -1]),
    zero_offset_counts=st.integers(-(10**6), 10**6),
)


@given(scalings, st.floats(-3.2, 3.2))
def test_round_trip_within_half_a_count(scaling, angle):
    counts = scaling.to_counts(angle)
    assert isinstance(counts, int)
    assert abs(scaling.to_rad(counts) - angle) <= 0.5 * scaling.resolution_rad * (1 + 1e-9)


@given(scalings, st.integers(-(10**8), 10**8))
def test_counts_round_trip_exact(scaling, counts):
    assert scaling.to_counts(scaling.to_rad(counts)) == counts


def test_formula_by_hand():
    # One joint revolution of a 50:1 gear with a 17-bit encoder is 50 · 131072 counts.
    s = JointScaling(131072, 50.0, -1, 1234)
    assert s.to_counts(2 * math.pi) == 1234 - 50 * 131072
    assert s.counts_per_rad == pytest.approx(50 * 131072 / (2 * math.pi))
    assert s.resolution_rad == pytest.approx(2 * math.pi / (50 * 131072))
    assert s.to_rad(1234) == 0.0
    assert s.rate_to_counts(1.0) == pytest.approx(-s.counts_per_rad)


def test_vectorised_matches_scalar():
    s = JointScaling(131072, 100.0, 1, 0)
    angles = np.linspace(-1, 1, 11)
    counts = s.to_counts_array(angles)
    assert counts.dtype == np.int64
    assert list(counts) == [s.to_counts(a) for a in angles]
    np.testing.assert_allclose(s.to_rad_array(counts), angles, atol=s.resolution_rad)


def test_i32_range_and_bad_angles():
    s = JointScaling(131072, 100.0, 1, 0)
    low, high = s.range_rad
    assert s.to_counts(high - 1e-6) <= I32_MAX
    with pytest.raises(ScalingError):
        s.to_counts(high + 1e-3)
    assert s.to_counts(low + 1e-6) >= I32_MIN
    for bad in (math.nan, math.inf):
        with pytest.raises(ScalingError):
            s.to_counts(bad)
    with pytest.raises(ScalingError):
        s.to_counts_array([0.0, 1e6])


@pytest.mark.parametrize(
    'kwargs',
    [
        {'counts_per_rev': 0},
        {'counts_per_rev': 1.5},
        {'gear_ratio': 0.0},
        {'gear_ratio': math.nan},
        {'direction': 0},
        {'direction': 2},
        {'zero_offset_counts': 2**31},
    ],
)
def test_invalid_parameters(kwargs):
    args = {
        'counts_per_rev': 4096,
        'gear_ratio': 10.0,
        'direction': 1,
        'zero_offset_counts': 0,
    } | kwargs
    with pytest.raises(ScalingError):
        JointScaling(**args)


def test_from_shipped_parameters(platform_yaml):
    params = load_parameters(platform_yaml)
    for joint in ('yaw', 'crank'):
        s = JointScaling.from_parameters(params, joint)
        assert s.counts_per_rev == params[f'drives.{joint}.counts_per_rev']
        # The i32 range covers several joint turns: no overflow in the working range.
        assert s.range_rad[0] < -2 * math.pi and s.range_rad[1] > 2 * math.pi
    with pytest.raises(ScalingError, match=r'drives\.pitch\.counts_per_rev'):
        JointScaling.from_parameters(params, 'pitch')
    with pytest.raises(ScalingError):
        JointScaling.from_parameters(params | {'drives.yaw.direction': 0.5}, 'yaw')

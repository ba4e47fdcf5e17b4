"""A frame's arrival time on a local clock, from the bus's timestamp."""

import math

from hypothesis import given
from hypothesis import strategies as st

from spheroplat_ros.core.can.frame_time import MAX_FRAME_AGE, arrival_time

times = st.floats(-1e9, 1e9, allow_nan=False)


@given(
    wall_now=st.floats(1e9, 2e9), age=st.floats(-10.0, 10.0), now=times, lag=st.floats(0.0, 5.0)
)
def test_a_plausible_timestamp_is_taken_back_by_its_age_and_never_past_now(
    wall_now, age, now, lag
):
    got = arrival_time(wall_now - age, wall_now, now, not_before=now - lag)
    assert got <= now
    if 0.0 <= age <= MAX_FRAME_AGE:
        assert math.isclose(got, max(now - lag, now - age), abs_tol=1e-6)
    else:  # in the future or too old: another time base, the present
        assert got == now


def test_a_nan_timestamp_is_the_present():
    assert arrival_time(math.nan, 100.0, 5.0) == 5.0

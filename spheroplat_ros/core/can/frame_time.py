"""When a CAN frame arrived, on a local clock, from the timestamp the bus gave it.

python-can stamps every frame it receives: SocketCAN with the kernel's receive time,
its virtual bus with the sender's send time, both as Unix time (s). A thread that
handles the frame later (starved of the CPU, behind a queue) can still act on the time
it arrived, taken back to its own clock. A timestamp that cannot be of this time base
(in the future, or older than :data:`MAX_FRAME_AGE`: a replayed log's, a test's
synthesised times) is not trusted: the frame counts as arriving now.
"""

from __future__ import annotations

import math

#: s: a frame older than this (or stamped in the future) is taken to carry a timestamp of
#: another time base (a log's, a test's), and counts as arriving now.
MAX_FRAME_AGE = 1.0


def frame_age(
    frame_timestamp: float, wall_now: float, max_age: float = MAX_FRAME_AGE
) -> float | None:
    """How long ago (s) a frame stamped ``frame_timestamp`` arrived, or None if unknown.

    ``wall_now`` is the present on the frames' time base (Unix time, s). None when the
    stamp cannot be of that time base: in the future, or older than ``max_age`` s.

    >>> frame_age(99.5, wall_now=100.0)
    0.5
    >>> frame_age(0.0, wall_now=100.0) is None  # an unstamped frame (python-can's 0.0)
    True
    """
    age = wall_now - frame_timestamp
    if not 0.0 <= age <= max_age:  # also NaN
        return None
    return age


def arrival_time(
    frame_timestamp: float,
    wall_now: float,
    now: float,
    not_before: float = -math.inf,
    max_age: float = MAX_FRAME_AGE,
) -> float:
    """When (on the local clock, s) a frame stamped ``frame_timestamp`` arrived.

    ``wall_now`` is the present on the frames' time base (Unix time, s) and ``now`` on
    the local clock; the frame arrived ``wall_now - frame_timestamp`` ago. The result
    is never before ``not_before`` (the previous frame's) nor after ``now``.

    >>> arrival_time(99.5, wall_now=100.0, now=5.0)
    4.5
    >>> arrival_time(50.0, wall_now=100.0, now=5.0)  # not of this time base: the present
    5.0
    >>> arrival_time(99.5, wall_now=100.0, now=5.0, not_before=4.75)
    4.75
    """
    age = frame_age(frame_timestamp, wall_now, max_age)
    if age is None:
        return now
    return min(now, max(not_before, now - age))

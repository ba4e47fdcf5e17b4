"""Setpoints for the master: joint targets by name, checked before the cycle sees them.

:func:`parse_setpoint` turns a ``sensor_msgs/JointState``-like message (names, positions
in rad, optional velocities in rad/s) into a :class:`Setpoint` of the driven joints, or
refuses it with a :class:`SetpointError`. What the cycle does with a valid setpoint
(limits, clamping, the watchdog) is :class:`~.drive_master.DriveMaster`'s.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS


class SetpointError(ValueError):
    """A setpoint message that cannot be used (names, lengths, non-finite values)."""


@dataclass(frozen=True)
class Setpoint:
    """Joint targets: positions (rad) and feed-forward velocities (rad/s), by joint name."""

    positions: Mapping[str, float]
    velocities: Mapping[str, float]
    received: float  #: s, master's clock


def parse_setpoint(
    names: Sequence[str],
    positions: Sequence[float],
    velocities: Sequence[float],
    received: float,
    joints: Iterable[str] = ACTIVE_JOINTS,
) -> Setpoint:
    """Check a JointState-like setpoint and pick the driven joints by name.

    Refuses (:class:`SetpointError`) missing joints, duplicated names, lengths that do not
    match (velocities may be empty: no feed-forward) and non-finite values.

    >>> parse_setpoint(['crank', 'yaw'], [0.1, 0.2], [], 0.0).positions
    {'yaw': 0.2, 'crank': 0.1}
    >>> parse_setpoint(['yaw', 'crank'], [float('nan'), 0.0], [], 0.0)
    Traceback (most recent call last):
    ...
    spheroplat_ros.core.driver.setpoints.SetpointError: yaw position is not finite: nan
    """
    names = list(names)
    if len(set(names)) != len(names):
        raise SetpointError(f'duplicated joint names {names}')
    if len(positions) != len(names):
        raise SetpointError(f'{len(names)} names but {len(positions)} positions')
    if len(velocities) not in (0, len(names)):
        raise SetpointError(f'{len(names)} names but {len(velocities)} velocities')
    out_pos: dict[str, float] = {}
    out_vel: dict[str, float] = {}
    for joint in joints:
        if joint not in names:
            raise SetpointError(f'joint {joint!r} missing from names {names}')
        i = names.index(joint)
        position = float(positions[i])
        velocity = float(velocities[i]) if velocities else 0.0
        if not math.isfinite(position):
            raise SetpointError(f'{joint} position is not finite: {position}')
        if not math.isfinite(velocity):
            raise SetpointError(f'{joint} velocity is not finite: {velocity}')
        out_pos[joint], out_vel[joint] = position, velocity
    return Setpoint(out_pos, out_vel, received)

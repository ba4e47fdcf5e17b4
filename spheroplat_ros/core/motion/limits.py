"""Joint limits of the platform and a limiter that never violates them.

Both the cueing node (to shape its setpoints) and the driver (as the last line of
defence, whatever it receives) move each joint through a :class:`MotionLimiter`:

* the position stays inside the joint's range (yaw may be continuous instead),
* the velocity stays within ``max_velocity`` (rad/s),
* the acceleration stays within ``max_acceleration`` (rad/s²),
* and the position never steps: each cycle it moves by ``velocity * dt``.

The limiter tracks a target with a discrete-time braking curve: the largest velocity
from which the joint can still stop, decelerating at ``max_acceleration``, before the
target or a range end, exact for the semi-implicit integration used here
(``v += a·dt; x += v·dt``; see :func:`braking_speed`).

>>> limiter = MotionLimiter(JointRange(-1.0, 1.0), max_velocity=0.5, max_acceleration=2.0)
>>> for _ in range(2000):
...     state = limiter.step(5.0, dt=0.004)  # a target beyond the range
>>> round(state.position, 6), round(state.velocity, 6)
(1.0, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from spheroplat_ros.core.motion.kinematics import PlatformKinematics
from spheroplat_ros.core.parameters import ParameterSpec


def _limit(name: str, unit: str, text: str, low: float, high: float) -> ParameterSpec:
    return ParameterSpec(f'limits.{name}', float, unit, text, low, high, read_only=True)


#: ``limits.*`` of the joints, shared by the cueing node (shaping) and the driver
#: (enforcing); read-only in both.
JOINT_LIMIT_PARAMETERS: tuple[ParameterSpec, ...] = (
    _limit('tilt', 'rad', 'chair tilt limit α (the crank range follows from it)', 1e-3, 1.5),
    ParameterSpec(
        'limits.yaw_continuous',
        bool,
        '',
        'true: the turntable turns without end stops (slip ring)',
        read_only=True,
    ),
    _limit(
        'yaw_min', 'rad', 'lowest turntable angle, its end stop (when not continuous)', -100.0, 0.0
    ),
    _limit(
        'yaw_max', 'rad', 'highest turntable angle, its end stop (when not continuous)', 0.0, 100.0
    ),
    _limit('yaw_velocity', 'rad/s', 'turntable speed limit', 1e-3, 100.0),
    _limit('yaw_acceleration', 'rad/s²', 'turntable acceleration limit', 1e-3, 1e3),
    _limit('crank_velocity', 'rad/s', 'input crank speed limit', 1e-3, 100.0),
    _limit('crank_acceleration', 'rad/s²', 'input crank acceleration limit', 1e-3, 1e3),
)
#: ``limits.head_radius``: the state node judges the head against it, and lets it change.
HEAD_SPHERE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'limits.head_radius',
        float,
        'm',
        'radius r of the sphere the head centre must stay inside',
        1e-4,
        1.0,
    ),
)
#: Every ``limits.*`` parameter.
LIMIT_PARAMETERS = (*JOINT_LIMIT_PARAMETERS, *HEAD_SPHERE_PARAMETERS)


class LimitsError(ValueError):
    """Limits that are missing, not finite, or inconsistent."""


@dataclass(frozen=True)
class JointRange:
    """Position range of a joint (rad); ``continuous`` joints have none and wrap."""

    lower: float = -math.inf
    upper: float = math.inf
    continuous: bool = False

    def __post_init__(self) -> None:
        if self.continuous:
            return
        if not (math.isfinite(self.lower) and math.isfinite(self.upper)):
            raise LimitsError('a joint that is not continuous needs a finite range')
        if not self.lower < self.upper:
            raise LimitsError(f'empty range [{self.lower}, {self.upper}]')

    @property
    def neutral(self) -> float:
        """The neutral position (0 rad), clamped into the range."""
        return self.clamp(0.0)

    def clamp(self, position: float) -> float:
        """Clamp a position (rad) into the range (identity for continuous joints)."""
        if self.continuous:
            return position
        return min(max(position, self.lower), self.upper)

    def contains(self, position: float, tolerance: float = 1e-12) -> bool:
        """Return whether ``position`` (rad) lies in the range, within ``tolerance``."""
        return self.continuous or (self.lower - tolerance <= position <= self.upper + tolerance)


@dataclass(frozen=True)
class JointLimits:
    """Range, speed (rad/s) and acceleration (rad/s²) limits of one joint."""

    range: JointRange
    max_velocity: float
    max_acceleration: float

    def __post_init__(self) -> None:
        for name in ('max_velocity', 'max_acceleration'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise LimitsError(f'{name} must be positive and finite, got {value!r}')


def _number(params: Mapping[str, Any], name: str) -> float:
    try:
        value = float(params[name])
    except KeyError as exc:
        raise LimitsError(f'missing parameter {name}') from exc
    except (TypeError, ValueError) as exc:
        raise LimitsError(f'parameter {name} is not a number: {params[name]!r}') from exc
    if not math.isfinite(value):
        raise LimitsError(f'parameter {name} is not finite')
    return value


def platform_limits(
    params: Mapping[str, Any], kinematics: PlatformKinematics
) -> dict[str, JointLimits]:
    """Return ``{'yaw': JointLimits, 'crank': JointLimits}`` from flat parameters.

    The crank's range is the one that keeps the chair within ``limits.tilt``.
    """
    tilt = _number(params, 'limits.tilt')
    if not 0.0 < tilt < math.pi / 2:
        raise LimitsError(f'limits.tilt must be in (0, π/2) rad, got {tilt}')
    crank_lo, crank_hi = kinematics.crank_limits(tilt)
    continuous = bool(params['limits.yaw_continuous'])
    yaw_range = (
        JointRange(continuous=True)
        if continuous
        else JointRange(_number(params, 'limits.yaw_min'), _number(params, 'limits.yaw_max'))
    )
    if not yaw_range.contains(0.0):
        raise LimitsError('the yaw range must contain the neutral position 0 rad')
    return {
        'yaw': JointLimits(
            yaw_range,
            _number(params, 'limits.yaw_velocity'),
            _number(params, 'limits.yaw_acceleration'),
        ),
        'crank': JointLimits(
            JointRange(crank_lo, crank_hi),
            _number(params, 'limits.crank_velocity'),
            _number(params, 'limits.crank_acceleration'),
        ),
    }


def braking_speed(distance: float, max_acceleration: float, dt: float) -> float:
    """Largest speed (rad/s) from which a joint stops within ``distance`` (rad).

    Exact for the limiter's integration with period ``dt`` (s): from ``v = (m + f)·a·dt``
    (m whole steps of deceleration, 0 <= f < 1) the speeds m + f, m - 1 + f, ..., f cover
    ``a·dt²·((m + 1)·f + m(m + 1)/2)``. Solving that for the largest v within ``distance``
    gives the curve below; its last step lands on the target, never past it.

    >>> round(braking_speed(6 * 2.0 * 0.01**2, 2.0, 0.01), 12)  # steps of 3 + 2 + 1 a·dt²
    0.06
    """
    if distance <= 0.0:
        return 0.0
    step = max_acceleration * dt
    steps_of_travel = distance / (step * dt)  # distance in units of a·dt²
    whole = math.floor((math.sqrt(1.0 + 8.0 * steps_of_travel) - 1.0) / 2.0)
    fraction = (steps_of_travel - whole * (whole + 1) / 2.0) / (whole + 1)
    return step * (whole + min(max(fraction, 0.0), 1.0))


def soft_saturate(value: float | np.ndarray, limit: float, knee: float = 0.8) -> Any:
    """Saturate smoothly: identity below ``knee·limit``, then approach ``limit`` (C¹).

    Above the knee, the excess is compressed with tanh so that the output never exceeds
    ``limit`` and its slope is continuous (1 at the knee, 0 at infinity).

    >>> float(soft_saturate(0.5, 1.0)), float(soft_saturate(10.0, 1.0)) <= 1.0
    (0.5, True)
    """
    if not (limit > 0.0 and 0.0 < knee < 1.0):
        raise LimitsError('soft_saturate needs limit > 0 and 0 < knee < 1')
    x = np.asarray(value, dtype=np.float64)
    start = knee * limit
    room = limit - start
    magnitude = np.abs(x)
    squeezed = start + room * np.tanh((magnitude - start) / room)
    out = np.where(magnitude <= start, x, np.sign(x) * squeezed)
    return out if out.ndim else float(out)


@dataclass(frozen=True)
class JointMotion:
    """Position (rad), velocity (rad/s) and acceleration (rad/s²) of one joint."""

    position: float
    velocity: float
    acceleration: float


class MotionLimiter:
    """Moves one joint toward a target within its range, speed and acceleration limits.

    The state starts at rest at ``initial`` (default: the range's neutral). ``step`` may
    be called with any float target, including NaN or inf: a non-finite target is
    ignored (the joint brakes to a stop where it is), never propagated.
    """

    def __init__(
        self,
        joint_range: JointRange,
        max_velocity: float,
        max_acceleration: float,
        initial: float | None = None,
    ) -> None:
        self.limits = JointLimits(joint_range, max_velocity, max_acceleration)
        start = joint_range.neutral if initial is None else float(initial)
        if not (math.isfinite(start) and joint_range.contains(start)):
            raise LimitsError(f'initial position {start!r} is outside the range')
        self._position = start
        self._velocity = 0.0

    @classmethod
    def for_joint(cls, limits: JointLimits, initial: float | None = None) -> MotionLimiter:
        """Build from a :class:`JointLimits`."""
        return cls(limits.range, limits.max_velocity, limits.max_acceleration, initial)

    @property
    def state(self) -> JointMotion:
        """Current position and velocity (acceleration not tracked: 0)."""
        return JointMotion(self._position, self._velocity, 0.0)

    def reset(self, position: float, velocity: float = 0.0) -> None:
        """Set the state, e.g. to the measured position before motion starts."""
        if not (math.isfinite(position) and math.isfinite(velocity)):
            raise LimitsError('reset needs finite position and velocity')
        if not self.limits.range.contains(position, tolerance=1e-9):
            raise LimitsError(f'position {position} rad is outside the range')
        self._position = self.limits.range.clamp(position)
        self._velocity = velocity

    def step(self, target: float, dt: float, target_velocity: float = 0.0) -> JointMotion:
        """Advance one period ``dt`` (s) toward ``target`` (rad), return the new motion.

        ``target_velocity`` (rad/s) is a feed-forward of how fast the target moves; it
        lets the joint follow a feasible trajectory without lag.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            raise LimitsError(f'dt must be positive and finite, got {dt!r}')
        lim = self.limits
        rng = lim.range
        pos, vel = self._position, self._velocity
        if not (math.isfinite(target) and math.isfinite(target_velocity)):
            target, target_velocity = pos, 0.0  # refuse: stop where we are
        if rng.continuous:
            error = math.remainder(target - pos, 2.0 * math.pi)
        else:
            error = rng.clamp(target) - pos
        # Velocity wanted: the feed-forward plus closing the error on the braking curve.
        brake = braking_speed(abs(error), lim.max_acceleration, dt)
        wanted = target_velocity + math.copysign(brake, error)
        # Never faster than the speed limit, nor than what can stop before a range end.
        ceiling = lim.max_velocity
        up, down = ceiling, ceiling
        if not rng.continuous:
            up = min(ceiling, braking_speed(rng.upper - pos, lim.max_acceleration, dt))
            down = min(ceiling, braking_speed(pos - rng.lower, lim.max_acceleration, dt))
        wanted = min(max(wanted, -down), up)
        step = lim.max_acceleration * dt
        new_vel = vel + min(max(wanted - vel, -step), step)
        new_pos = pos + new_vel * dt
        if not rng.continuous:
            new_pos = rng.clamp(new_pos)  # guards rounding only; the curve keeps it inside
        self._position, self._velocity = new_pos, new_vel
        return JointMotion(new_pos, new_vel, (new_vel - vel) / dt)

"""The physics of a simulated drive: its motor, load and position loop, in motor counts.

Nothing here knows CAN or CiA 402. :class:`~.drive.SimulatedDrive` decides from its power
state what the motor does in each integration step (follow the demand, brake on a ramp,
coast down on the holding brake) and calls :class:`Motor` for it:

* :class:`MotorModel`: the motor's limits (velocity, acceleration: the torque limit) and
  the loop's gains, and :meth:`MotorModel.steps`, the integration steps of a time span.
* :class:`DemandSegment`: cyclic synchronous position's demand, a target interpolated
  linearly from the previous demand over the interpolation period (0x60C2).
* :class:`Motor`: position, velocity and hold position, advanced one step at a time by
  :meth:`Motor.follow` (position loop with velocity feed-forward, first-order velocity
  lag, both limits) or :meth:`Motor.brake` (constant deceleration to standstill).

Positions are counts, velocities counts/s, accelerations counts/s², times s. At a
constant demand velocity v the steady following error is ``(1 - feedforward)·v /
position_gain``:

>>> model = MotorModel(max_velocity=2.0e6, max_acceleration=8.0e6)
>>> motor, velocity, dt = Motor(model, 0.0), 1.0e6, model.integration_step
>>> for k in range(2000):  # 1 s of a demand moving at 1e6 counts/s from 0
...     motor.follow(velocity * k * dt, velocity, dt)
>>> round(velocity * 2000 * dt - motor.position)  # demand at 1 s: (1 - 0.9) * 1e6 / 100
1000
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Below these the motor counts as standing still (counts/s) and on target (counts).
REST_VELOCITY = 1e-3
REST_POSITION = 1e-3


@dataclass(frozen=True)
class MotorModel:
    """Motor, load and position loop of a simulated drive, in motor counts.

    ``max_velocity`` (counts/s) and ``max_acceleration`` (counts/s², the torque limit)
    bound the motor; the loop is ``v_cmd = feedforward·v_demand + position_gain·e``, the
    velocity follows ``v_cmd`` with ``velocity_time_constant`` (s). At a constant demand
    velocity v the steady following error is ``(1 - feedforward)·v / position_gain``.
    """

    max_velocity: float
    max_acceleration: float
    position_gain: float = 100.0  #: 1/s
    velocity_time_constant: float = 0.005  #: s
    velocity_feedforward: float = 0.9  #: 0..1
    integration_step: float = 0.0005  #: s

    def __post_init__(self) -> None:
        positive = (
            'max_velocity',
            'max_acceleration',
            'position_gain',
            'velocity_time_constant',
            'integration_step',
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'MotorModel.{name} must be positive, got {value!r}')
        if not 0.0 <= self.velocity_feedforward <= 1.0:
            raise ValueError('MotorModel.velocity_feedforward must be in [0, 1]')
        if self.integration_step > self.velocity_time_constant:
            raise ValueError('MotorModel.integration_step must not exceed the time constant')

    def steps(self, span: float) -> tuple[int, float]:
        """Split ``span`` s (> 0) into equal steps of at most ``integration_step``: (count, s).

        >>> MotorModel(1e6, 4e6).steps(0.004), MotorModel(1e6, 4e6).steps(0.0001)
        ((8, 0.0005), (1, 0.0001))
        """
        count = max(1, math.ceil(span / self.integration_step - 1e-9))
        return count, span / count


@dataclass
class DemandSegment:
    """The demand's linear interpolation from ``start`` to ``end`` (counts) over ``period`` s."""

    t0: float
    start: float
    end: float
    period: float

    def at(self, t: float) -> tuple[float, float]:
        """Demand position (counts) and velocity (counts/s) at time ``t``."""
        if self.period <= 0.0 or t >= self.t0 + self.period:
            return self.end, 0.0
        fraction = max(0.0, (t - self.t0) / self.period)
        velocity = (self.end - self.start) / self.period
        return self.start + (self.end - self.start) * fraction, velocity


@dataclass
class Motor:
    """The motor's state (counts, counts/s) and its dynamics under ``model``."""

    model: MotorModel
    position: float  #: counts
    velocity: float = 0.0  #: counts/s
    hold: float = 0.0  #: counts, where a stopped, enabled motor holds

    def follow(self, demand: float, demand_velocity: float, dt: float) -> None:
        """One step of ``dt`` s of the position loop towards ``demand`` (counts).

        ``demand_velocity`` (counts/s) is fed forward. The commanded velocity is limited
        to ``max_velocity``, the motor's acceleration to ``max_acceleration``; explicit
        Euler: the demand is the one at the step's start. A motor within
        :data:`REST_POSITION` of a demand that stands still, slower than
        :data:`REST_VELOCITY`, settles exactly on it.
        """
        model = self.model
        error = demand - self.position
        commanded = model.velocity_feedforward * demand_velocity + model.position_gain * error
        commanded = max(-model.max_velocity, min(model.max_velocity, commanded))
        accel = (commanded - self.velocity) / model.velocity_time_constant
        accel = max(-model.max_acceleration, min(model.max_acceleration, accel))
        self.velocity += accel * dt
        self.position += self.velocity * dt
        if (
            demand_velocity == 0.0
            and abs(error) <= REST_POSITION
            and abs(self.velocity) <= REST_VELOCITY
        ):
            self.position, self.velocity = demand, 0.0

    def brake(self, deceleration: float, dt: float) -> None:
        """One step of ``dt`` s braking at ``deceleration`` (counts/s²), never beyond rest."""
        change = min(abs(self.velocity), deceleration * dt)
        velocity = self.velocity - math.copysign(change, self.velocity)
        self.position += 0.5 * (self.velocity + velocity) * dt
        self.velocity = velocity

    def at_rest(self, demand: float, demand_velocity: float) -> bool:
        """Return True if a step changes nothing: the motor still, on a constant demand."""
        return (
            self.velocity == 0.0
            and demand_velocity == 0.0
            and abs(demand - self.position) <= REST_POSITION
        )

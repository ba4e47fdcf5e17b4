"""Input conventions: how each motion source states specific force and angular velocity.

The cueing works in the vehicle's body frame per REP 103 (x forward, y left, z up: FLU)
with ``linear_acceleration`` the *specific force* including gravity (REP 145: an IMU at
rest reads +9.81 m/s² on z). Sources differ, so the node's ``cueing.input_convention``
names one of :data:`PRESETS`, which converts a sample to that frame:

1. scale the angular velocity to rad/s (``angular_velocity_scale``),
2. flip the signs the source gets wrong (``specific_force_signs`` /
   ``angular_velocity_signs``, in the source's axes),
3. change axes to FLU (``frame``: ``flu`` unchanged; ``frd`` forward-right-down, which
   is also the body frame of NED conventions, maps (x, y, z) -> (x, -y, -z); a proper
   rotation, so angular velocity maps the same way),
4. add gravity when the source sends kinematic acceleration (``gravity_included`` false):
   +9.80665 m/s² on z, assuming a level vehicle (such sources carry no attitude),
5. drop the angular velocity when the source's rotations are not the vehicle's
   (``use_angular_velocity`` false: a telexistence head IMU turns with the operator's head).

>>> f, w = PRESETS['airsim'].to_flu((1.0, 0.5, -9.8), (0.0, 0.0, 0.1))
>>> [round(v, 6) for v in f], [round(v, 6) for v in w]
([1.0, -0.5, 9.8], [0.0, -0.0, -0.1])
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Literal

from spheroplat_ros.core.physics import STANDARD_GRAVITY

logger = logging.getLogger(__name__)

Frame = Literal['flu', 'frd']
Vector = tuple[float, float, float]


class ConventionError(ValueError):
    """An unknown convention name."""


@dataclass(frozen=True)
class InputConvention:
    """How one source states its motion; :meth:`to_flu` converts to REP 103 / REP 145."""

    name: str
    description: str
    frame: Frame = 'flu'
    gravity_included: bool = True
    specific_force_signs: Vector = (1.0, 1.0, 1.0)
    angular_velocity_signs: Vector = (1.0, 1.0, 1.0)
    angular_velocity_scale: float = 1.0
    use_angular_velocity: bool = True
    reference: str = ''

    def to_flu(
        self,
        linear: tuple[float, float, float],
        angular: tuple[float, float, float] | None,
        gravity_included: bool | None = None,
    ) -> tuple[Vector, Vector | None]:
        """Convert one sample: (specific force m/s², angular velocity rad/s) in FLU.

        ``linear`` is the source's linear acceleration or specific force, ``angular`` its
        angular velocity (``None`` when the source has none); ``gravity_included``
        overrides the preset's (for topics whose message type states it, e.g. Accel).
        Returns ``(f, None)`` where the angular velocity is absent or not to be used.
        """
        sx, sy, sz = self.specific_force_signs
        fx, fy, fz = sx * linear[0], sy * linear[1], sz * linear[2]
        if self.frame == 'frd':
            fy, fz = -fy, -fz
        with_gravity = self.gravity_included if gravity_included is None else gravity_included
        if not with_gravity:
            fz += STANDARD_GRAVITY
        if angular is None or not self.use_angular_velocity:
            return (fx, fy, fz), None
        k = self.angular_velocity_scale
        ax, ay, az = self.angular_velocity_signs
        wx, wy, wz = ax * k * angular[0], ay * k * angular[1], az * k * angular[2]
        if self.frame == 'frd':
            wy, wz = -wy, -wz
        return (fx, fy, fz), (wx, wy, wz)


#: The named presets; the docs' input-convention table is written from this.
PRESETS: dict[str, InputConvention] = {
    c.name: c
    for c in (
        InputConvention(
            'rep103',
            'REP 103 body frame (FLU), specific force with gravity (REP 145)',
            reference='REP 103, REP 145',
        ),
        InputConvention(
            'gazebo',
            'Gazebo (gz-sim) IMU through ros_gz_bridge: FLU, gravity included',
            reference='gz-sensors ImuSensor subtracts the gravity vector: +9.81 on z at rest; '
            'ros_gz_bridge copies gz.msgs.IMU fields into sensor_msgs/Imu',
        ),
        InputConvention(
            'carla',
            "CARLA's left-handed IMU axes passed through: y of linear_acceleration, x and "
            'z of angular_velocity flipped',
            specific_force_signs=(1.0, -1.0, 1.0),
            angular_velocity_signs=(-1.0, 1.0, -1.0),
            reference='carla-simulator/ros-bridge PR #267 (fixed in 2020; older bridges '
            'ship the flipped signs); carla issue #8897 (CARLA 0.10 native ROS 2: '
            'linear_acceleration.y and angular_velocity.z negated)',
        ),
        InputConvention(
            'airsim',
            'AirSim: body NED axes (forward-right-down), specific force with gravity',
            frame='frd',
            reference='AirSim ImuSimple (NED); PR #3801 changed the sign of gravity on z '
            'only, which the horizontal cues do not use',
        ),
        InputConvention(
            'telexistence',
            "telexistence robot's head IMU: FLU with gravity; its rotations are the "
            "operator's own head motion, so angular velocity is not used",
            use_angular_velocity=False,
            reference='REP 103/145 head IMU; the robot head follows the HMD',
        ),
        InputConvention(
            'comma2k19',
            'comma2k19 recordings: forward-right-down, specific force with gravity',
            frame='frd',
            reference='extdata/vehicle_motion/comma2k19_example/SOURCES.md',
        ),
        InputConvention(
            'balzer82',
            'balzer82 car-PC log: FLU axes whose accelerometer reads minus the specific '
            'force, gyro in deg/s (the mount tilt is calibrated by the CSV loader)',
            specific_force_signs=(-1.0, -1.0, -1.0),
            angular_velocity_scale=math.pi / 180.0,
            reference='extdata/vehicle_motion/balzer82_carpc/SOURCES.md and docs/cueing.md',
        ),
    )
}


def convention(name: str) -> InputConvention:
    """Return the preset called ``name``; :class:`ConventionError` lists the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConventionError(
            f'unknown input convention {name!r}; known: {", ".join(PRESETS)}'
        ) from None


def _vector(v: tuple[float, float, float]) -> Vector:
    return float(v[0]), float(v[1]), float(v[2])


class OdometryToSpecificForce:
    """Specific force from odometry's body velocity, without a noisy derivative.

    nav_msgs/Odometry carries the body-frame velocity v and angular velocity ω (REP 103)
    but no acceleration. The specific force is f = dv/dt + ω × v + g·ẑ (level vehicle).
    dv/dt is taken for the velocity linear between samples (exact for each interval),
    then low-passed with time constant ``time_constant`` (s), discretised exactly for
    each interval (α = e^(-Δt/τ)), so that velocity quantisation does not come through
    as spikes.

    >>> odo = OdometryToSpecificForce(time_constant=0.05)
    >>> _ = odo.update(0.0, (10.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    >>> for k in range(1, 100):
    ...     f = odo.update(0.01 * k, (10.0 - 0.02 * k, 0.0, 0.0), (0.0, 0.0, 0.0))
    >>> round(f[0], 6), round(f[2], 5)
    (-2.0, 9.80665)
    """

    #: m/s²: a velocity that changes faster than this between two samples has jumped (a
    #: glitch, a reset of the odometry), it did not accelerate: the derivative restarts.
    #: As high as ``cueing.max_specific_force`` may be set.
    MAX_ACCELERATION = 1000.0

    def __init__(self, time_constant: float = 0.05) -> None:
        if not (math.isfinite(time_constant) and time_constant > 0.0):
            raise ConventionError('the odometry time constant must be positive')
        self.time_constant = time_constant
        self._time: float | None = None
        self._velocity: Vector = (0.0, 0.0, 0.0)
        self._accel = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        """Forget the history (after a gap): the next sample starts afresh."""
        self._time = None
        self._accel = [0.0, 0.0, 0.0]

    def _restart(self, time: float, velocity: Vector) -> None:
        self.reset()
        self._time, self._velocity = time, _vector(velocity)

    def update(self, time: float, velocity: Vector, angular_velocity: Vector) -> Vector | None:
        """Take one odometry sample (s, m/s, rad/s); return f (m/s²), or None for the first.

        A sample at the time of the last is ignored (None), and so is one with a NaN or
        an infinity, which never reaches the history. One whose time goes back, or whose
        velocity jumps (:data:`MAX_ACCELERATION`), starts afresh (None): one bad sample
        costs one, never every sample after it.

        >>> odo = OdometryToSpecificForce()
        >>> [odo.update(t, (v, 0.0, 0.0), (0.0, 0.0, 0.0)) is None
        ...  for t, v in ((0.0, 1.0), (0.01, 1e300), (0.02, 1.0), (0.03, 1.0))]
        [True, True, True, False]
        """
        if not all(math.isfinite(x) for x in (time, *velocity, *angular_velocity)):
            return None
        if self._time is None or time < self._time:
            self._restart(time, velocity)
            return None
        dt = time - self._time
        if not dt > 0.0:
            return None
        slopes = [(velocity[i] - self._velocity[i]) / dt for i in range(3)]
        if not all(abs(slope) <= self.MAX_ACCELERATION for slope in slopes):
            self._restart(time, velocity)
            return None
        alpha = math.exp(-dt / self.time_constant)
        for i in range(3):
            self._accel[i] = alpha * self._accel[i] + (1.0 - alpha) * slopes[i]
        self._time, self._velocity = time, _vector(velocity)
        vx, vy, vz = velocity
        wx, wy, wz = angular_velocity
        cross = (wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx)
        a = self._accel
        return (a[0] + cross[0], a[1] + cross[1], a[2] + cross[2] + STANDARD_GRAVITY)

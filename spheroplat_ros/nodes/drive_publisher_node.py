"""A built-in vehicle: a recorded or scripted drive published as sensor_msgs/Imu.

It stands in for a simulator bridge: each sample of a drive (time, specific force and
angular velocity in the vehicle's FLU frame, gravity included as REP 145 says: +9.81 m/s²
on z at rest) goes out on ``vehicle/imu`` when its time has come, stamped with the wall
clock time it stands for (``start_time_unix_s`` + sample time). Orientation is not
known: ``orientation_covariance[0] = -1`` as sensor_msgs/Imu prescribes.

Used by ``spheroplat demo``, in-process beside the cueing, driver, simulated drives,
state and recorder nodes. The timer only looks up which samples are due.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rclpy.node import Node
from sensor_msgs.msg import Imu

from spheroplat_ros.nodes.shutdown import quiet_at_shutdown


class DrivePublisherNode(Node):
    """Publishes a drive's samples on ``vehicle/imu`` at their times (s from the start).

    ``time_s`` (n,) must increase; ``specific_force_mps2`` and ``angular_velocity_radps``
    are (n, 3) in FLU. Publishing starts at ``start_time_unix_s`` (default: now);
    ``period_s`` is how often the timer checks for due samples.
    """

    def __init__(
        self,
        time_s: ArrayLike,
        specific_force_mps2: ArrayLike,
        angular_velocity_radps: ArrayLike,
        *,
        start_time_unix_s: float | None = None,
        period_s: float = 0.005,
        frame_id: str = 'vehicle',
        **kwargs: Any,
    ) -> None:
        super().__init__('drive_publisher', **kwargs)
        self.time_s: NDArray[np.float64] = np.asarray(time_s, dtype=np.float64)
        self._force = np.asarray(specific_force_mps2, dtype=np.float64).reshape(-1, 3)
        self._rate = np.asarray(angular_velocity_radps, dtype=np.float64).reshape(-1, 3)
        if not (
            self.time_s.ndim == 1
            and len(self._force) == len(self._rate) == self.time_s.size
            and self.time_s.size > 0
        ):
            raise ValueError('a drive needs n times and n×3 force and rate samples, n > 0')
        if np.any(np.diff(self.time_s) <= 0.0):
            raise ValueError('drive sample times must increase')
        self.start_time_unix_s = time.time() if start_time_unix_s is None else start_time_unix_s
        self.frame_id = frame_id
        self.published = 0
        self._publisher = self.create_publisher(Imu, 'vehicle/imu', 100)
        self._timer = self.create_timer(period_s, self._publish_due)

    @classmethod
    def held_for(cls, motion: Any, **kwargs: Any) -> DrivePublisherNode:
        """Return a publisher of ``motion`` held until :attr:`start_time_unix_s` is set.

        ``motion`` has ``time``, ``specific_force`` and ``angular_velocity``; the timer
        checks at the drive's own sample period, within 2 to 20 ms. The demo's: it
        starts the drive once the platform is enabled.
        """
        times = np.asarray(motion.time, dtype=np.float64)
        sample_period = float(np.median(np.diff(times))) if times.size > 1 else 0.01
        return cls(
            times,
            motion.specific_force,
            motion.angular_velocity,
            start_time_unix_s=math.inf,
            period_s=min(max(sample_period, 0.002), 0.02),
            **kwargs,
        )

    @property
    def duration_s(self) -> float:
        """Time of the last sample (s from the start)."""
        return float(self.time_s[-1])

    @property
    def readers(self) -> int:
        """Subscriptions of ``vehicle/imu`` this publisher has matched."""
        return int(self._publisher.get_subscription_count())

    @property
    def finished(self) -> bool:
        """Whether every sample has been published."""
        return self.published >= self.time_s.size

    def elapsed_s(self) -> float:
        """Seconds of the drive played so far (negative before the start)."""
        return time.time() - self.start_time_unix_s

    @quiet_at_shutdown
    def _publish_due(self) -> None:
        due = int(np.searchsorted(self.time_s, self.elapsed_s(), side='right'))
        while self.published < due:
            self._publisher.publish(self._message(self.published))
            self.published += 1
        if self.finished:
            self._timer.cancel()

    def _message(self, index: int) -> Imu:
        message = Imu()
        stamp = self.start_time_unix_s + float(self.time_s[index])
        message.header.stamp.sec = int(stamp)
        message.header.stamp.nanosec = min(round((stamp - int(stamp)) * 1e9), 999_999_999)
        message.header.frame_id = self.frame_id
        message.orientation_covariance[0] = -1.0
        f, w = self._force[index], self._rate[index]
        a, g = message.linear_acceleration, message.angular_velocity
        a.x, a.y, a.z = (float(v) for v in f)
        g.x, g.y, g.z = (float(v) for v in w)
        return message

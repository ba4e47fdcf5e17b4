"""Joint angle (rad, at the joint) <-> drive position (counts, at the motor encoder).

``counts = zero_offset + direction · angle · counts_per_rev · gear_ratio / (2π)``

where ``counts_per_rev`` is the motor encoder's resolution (counts per motor revolution),
``gear_ratio`` the motor revolutions per joint revolution, ``direction`` +1 or -1 (the
sign of the motor's count for a positive joint angle) and ``zero_offset`` the count at
joint angle 0. Counts are the i32 of CiA 402 objects 0x607A / 0x6064.

>>> s = JointScaling(counts_per_rev=131072, gear_ratio=50.0, direction=-1, zero_offset_counts=100)
>>> s.to_counts(0.0), s.to_counts(math.pi / 50)
(100, -65436)
>>> round(s.to_rad(-65436), 12) == round(math.pi / 50, 12)
True
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spheroplat_ros.core.can.pdo import I32_MAX, I32_MIN
from spheroplat_ros.core.parameters import ParameterSpec

#: ``drives.<joint>.*`` of the scaling, see :meth:`JointScaling.from_parameters`; read-only
#: in every node (expanded per joint by :func:`~spheroplat_ros.core.parameters.expand`).
SCALING_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'drives.{joint}.counts_per_rev',
        int,
        'counts',
        'motor encoder counts per motor revolution of the {joint} drive',
        1,
        I32_MAX,
        read_only=True,
    ),
    ParameterSpec(
        'drives.{joint}.gear_ratio',
        float,
        '',
        'motor revolutions per {joint} joint revolution',
        1e-6,
        1e6,
        read_only=True,
    ),
    ParameterSpec(
        'drives.{joint}.direction',
        int,
        '',
        '+1 or -1: sign of the {joint} motor count for a positive joint angle',
        -1,
        1,
        choices=(1, -1),
        read_only=True,
    ),
    ParameterSpec(
        'drives.{joint}.zero_offset',
        int,
        'counts',
        '{joint} drive position at joint angle 0',
        I32_MIN,
        I32_MAX,
        read_only=True,
    ),
)


class ScalingError(ValueError):
    """Invalid scaling parameters, a non-finite angle or a count that does not fit i32."""


def _integral(value: Any) -> int:
    """``value`` as an int if it is a whole number (5 or 5.0), else ScalingError."""
    number = float(value)
    if not number.is_integer():
        raise ScalingError(f'expected a whole number, got {value!r}')
    return int(number)


@dataclass(frozen=True)
class JointScaling:
    """Scaling of one joint; immutable and validated on construction."""

    counts_per_rev: int
    gear_ratio: float
    direction: int = 1
    zero_offset_counts: int = 0

    def __post_init__(self) -> None:
        if (
            isinstance(self.counts_per_rev, bool)
            or not isinstance(self.counts_per_rev, int)
            or self.counts_per_rev <= 0
        ):
            raise ScalingError(
                f'counts_per_rev must be a positive int, got {self.counts_per_rev!r}'
            )
        if not (
            isinstance(self.gear_ratio, int | float)
            and math.isfinite(self.gear_ratio)
            and self.gear_ratio > 0.0
        ):
            raise ScalingError(f'gear_ratio must be a positive number, got {self.gear_ratio!r}')
        if self.direction not in (1, -1):
            raise ScalingError(f'direction must be +1 or -1, got {self.direction!r}')
        if (
            isinstance(self.zero_offset_counts, bool)
            or not isinstance(self.zero_offset_counts, int)
            or not I32_MIN <= self.zero_offset_counts <= I32_MAX
        ):
            raise ScalingError(f'zero_offset must be an i32, got {self.zero_offset_counts!r}')

    @property
    def counts_per_rad(self) -> float:
        """Motor counts per radian of the joint (unsigned)."""
        return self.counts_per_rev * self.gear_ratio / (2.0 * math.pi)

    @property
    def resolution_rad(self) -> float:
        """Joint angle of one count (rad)."""
        return 1.0 / self.counts_per_rad

    @property
    def range_rad(self) -> tuple[float, float]:
        """(lowest, highest) joint angle (rad) whose count fits an i32."""
        ends = sorted((self.to_rad(I32_MIN), self.to_rad(I32_MAX)))
        return ends[0], ends[1]

    def to_counts_array(self, angle_rad: ArrayLike) -> NDArray[np.int64]:
        """Vectorised :meth:`to_counts`: joint angles (rad) -> counts (rounded, i32-checked)."""
        angle = np.asarray(angle_rad, dtype=np.float64)
        if not np.all(np.isfinite(angle)):
            raise ScalingError(f'joint angle must be finite, got {angle_rad!r}')
        counts = np.rint(self.zero_offset_counts + self.direction * self.counts_per_rad * angle)
        if np.any(counts < I32_MIN) or np.any(counts > I32_MAX):
            raise ScalingError(
                f'joint angle {angle_rad!r} rad is beyond the i32 count range {self.range_rad} rad'
            )
        return counts.astype(np.int64)

    def to_counts(self, angle_rad: float) -> int:
        """Joint angle (rad) -> drive position (counts), rounded to the nearest count."""
        return int(self.to_counts_array(angle_rad))

    def to_rad_array(self, counts: ArrayLike) -> NDArray[np.float64]:
        """Vectorised :meth:`to_rad`: counts -> joint angles (rad)."""
        offset = np.asarray(counts, dtype=np.float64) - self.zero_offset_counts
        return self.direction * offset / self.counts_per_rad

    def to_rad(self, counts: int) -> float:
        """Drive position (counts) -> joint angle (rad)."""
        return float(self.to_rad_array(counts))

    def rate_to_counts(self, rate: float) -> float:
        """Joint rate (rad/s, rad/s², ...) -> motor counts/s (counts/s², ...), signed."""
        return self.direction * self.counts_per_rad * rate

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], joint: str) -> JointScaling:
        """Build from flat parameters ``drives.<joint>.counts_per_rev`` etc. (platform.yaml).

        >>> p = {'drives.yaw.counts_per_rev': 4096, 'drives.yaw.gear_ratio': 10.0,
        ...      'drives.yaw.direction': 1, 'drives.yaw.zero_offset': 0}
        >>> JointScaling.from_parameters(p, 'yaw').to_counts(2 * math.pi)
        40960
        """
        prefix = f'drives.{joint}.'
        try:
            return cls(
                counts_per_rev=_integral(params[prefix + 'counts_per_rev']),
                gear_ratio=float(params[prefix + 'gear_ratio']),
                direction=_integral(params[prefix + 'direction']),
                zero_offset_counts=_integral(params[prefix + 'zero_offset']),
            )
        except KeyError as exc:
            raise ScalingError(f'missing parameter {exc.args[0]}') from exc
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ScalingError):
                raise
            raise ScalingError(f'drives.{joint}: {exc}') from exc

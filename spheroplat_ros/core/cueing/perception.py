"""Vestibular perception models and thresholds used to score the motion cueing.

* Otoliths (specific force, per axis), Young & Meiry (1968) as used by Reid & Nahon::

      f̂/f = K (τa·s + 1) / ((τL·s + 1)(τS·s + 1)),  K = 0.4, τa = 13.2 s, τL = 5.33 s,
      τS = 0.66 s

  Its gain is K·τa/τL ≈ 0.99 between 1/τL and 1/τS (0.19-1.5 rad/s, where driving cues
  live) and K = 0.4 for sustained input (adaptation), so perceived values compare with
  the thresholds directly.
* Semicircular canals (angular velocity, per axis), Merfeld's two time constants: the
  cupula's long time constant τ1 ≈ 5.7 s and neural adaptation τA ≈ 80 s::

      ω̂/ω = τ1·s / (τ1·s + 1) · τA·s / (τA·s + 1)

* Thresholds (Benson et al.): ≈ 2 °/s in roll and pitch, ≈ 1.5 °/s in yaw, ≈ 0.06 m/s²
  of horizontal specific force.

>>> OTOLITH.transfer_function().dc_gain
0.4
>>> round(math.degrees(THRESHOLDS['angular_velocity_z']), 3)
1.5
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spheroplat_ros.core.cueing.filters import TransferFunction
from spheroplat_ros.core.physics import STANDARD_GRAVITY

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class OtolithModel:
    """Young & Meiry's otolith model: K(τa·s + 1)/((τL·s + 1)(τS·s + 1)); times in s."""

    gain: float = 0.4  #: K (dimensionless)
    lead_time_constant: float = 13.2  #: τa, s
    long_time_constant: float = 5.33  #: τL, s
    short_time_constant: float = 0.66  #: τS, s
    reference: str = 'Young & Meiry 1968; Reid & Nahon 1985 (UTIAS 296)'

    def transfer_function(self) -> TransferFunction:
        """Perceived / actual specific force, per axis."""
        tl, ts = self.long_time_constant, self.short_time_constant
        return TransferFunction(
            (self.gain * self.lead_time_constant, self.gain),
            (tl * ts, tl + ts, 1.0),
        )


@dataclass(frozen=True)
class CanalModel:
    """Semicircular canals: τ1·s/(τ1·s + 1) · τA·s/(τA·s + 1); times in s."""

    cupula_time_constant: float = 5.7  #: τ1, s
    adaptation_time_constant: float = 80.0  #: τA, s
    reference: str = 'Merfeld et al. 1993; Merfeld & Zupan 2002'

    def transfer_function(self) -> TransferFunction:
        """Perceived / actual angular velocity, per axis."""
        t1, ta = self.cupula_time_constant, self.adaptation_time_constant
        return TransferFunction((t1 * ta, 0.0, 0.0), (t1 * ta, t1 + ta, 1.0))


OTOLITH = OtolithModel()
CANAL = CanalModel()

#: Perception thresholds per channel: m/s² for specific force, rad/s for rotation.
THRESHOLDS: dict[str, float] = {
    'specific_force_x': 0.06,  # Benson, Spencer & Stott 1986 (horizontal plane)
    'specific_force_y': 0.06,
    'angular_velocity_x': math.radians(2.0),  # Benson 1989: roll ≈ 2.0 °/s
    'angular_velocity_y': math.radians(2.0),  # pitch ≈ 2.0 °/s
    'angular_velocity_z': math.radians(1.5),  # yaw ≈ 1.5 °/s
}


def perceived_specific_force(
    f: ArrayLike,
    dt: float,
    adapted_to: tuple[float, float, float] = (0.0, 0.0, STANDARD_GRAVITY),
) -> NDArray[np.float64]:
    """Perceived specific force (m/s²) of a series ``f`` (N, 3) sampled every ``dt`` s.

    The otoliths start adapted to ``adapted_to`` (default: sitting still, 1 g up), as if
    it had been felt forever before the first sample.
    """
    return _filter_columns(OTOLITH.transfer_function(), f, dt, adapted_to)


def perceived_angular_velocity(w: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Perceived angular velocity (rad/s) of a series ``w`` (N, 3), from rest."""
    return _filter_columns(CANAL.transfer_function(), w, dt, (0.0, 0.0, 0.0))


def _filter_columns(
    tf: TransferFunction, x: ArrayLike, dt: float, adapted_to: tuple[float, float, float]
) -> NDArray[np.float64]:
    """Filter each column, starting at equilibrium for ``adapted_to``."""
    series = np.asarray(x, dtype=np.float64)
    out = np.empty_like(series)
    for j in range(series.shape[1]):
        # linear: the response from equilibrium at x0 = response of (x - x0) from rest + K·x0
        x0 = adapted_to[j]
        out[:, j] = tf.filter_series(series[:, j] - x0, dt) + tf.dc_gain * x0
    return out

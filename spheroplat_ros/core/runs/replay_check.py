"""Does a replay reproduce a run? Compare joint states to the encoder's resolution.

A replay of a run's ``can.log`` feeds the state node the same TPDO1s, so it must publish
the same joint positions, to the resolution of the encoders: each position is a count
(:class:`~spheroplat_ros.core.motion.joint_scaling.JointScaling`) turned into rad. The state
node publishes once per drive cycle of the bus, every cycle, whatever its own timing
(:mod:`spheroplat_ros.core.state.platform_state`), so the replay publishes the recorded
positions again, and a recording taken at a lower rate (a subscriber that sampled the
states, or a run folder of a state node that published on a timer) is a subset of them.
The comparison is by value, one joint at a time: every recorded position of a joint must
be among the replay's positions of that joint, within the encoder's resolution. A
decoding error, a foreign frame taken for a TPDO1 or a lost cycle is a recorded
position that does not come back, and fails the check.

>>> import numpy as np
>>> from spheroplat_ros.core.runs.run_folder import TABLE_COLUMNS, Table
>>> cols = TABLE_COLUMNS['joint_states']
>>> recorded = Table(cols, np.array([[0.0, 0.1, 0.2] + [np.nan] * 6]))
>>> replayed = Table(cols, np.array([[5.0, 0.1, 0.2] + [0.0] * 6, [5.1, 0.3, 0.4] + [0.0] * 6]))
>>> result = joint_state_agreement(recorded, replayed, {'yaw_rad': 1e-6, 'crank_rad': 1e-6})
>>> [(a.joint, a.matched, a.rows) for a in result.values()]
[('yaw_rad', 1, 1), ('crank_rad', 1, 1)]
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import can
import numpy as np
from numpy.typing import ArrayLike, NDArray

from spheroplat_ros.core.can.canopen_ids import CobFunction, cob_id
from spheroplat_ros.core.can.pdo import FrameError, decode_tpdo1
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS
from spheroplat_ros.core.runs.run_folder import Table

logger = logging.getLogger(__name__)

#: Position columns of joint_states.csv and the drive whose encoder each one comes from.
POSITION_SOURCES = {
    'yaw_rad': 'yaw',
    'crank_rad': 'crank',
    'coupler_rad': 'crank',  # the passive joints are functions of the crank
    'output_crank_rad': 'crank',
}


@dataclass(frozen=True)
class JointAgreement:
    """How well a replay reproduced one joint's recorded positions (rad).

    ``matched`` of ``rows`` recorded positions were found in the replay within
    ``tolerance_rad``; ``max_error_rad`` is the largest distance from a recorded position
    to the nearest replayed one.
    """

    joint: str
    rows: int
    matched: int
    max_error_rad: float
    tolerance_rad: float

    def ok(self) -> bool:
        """Whether there were rows and every one of them matched."""
        return self.rows > 0 and self.matched == self.rows

    def describe(self) -> str:
        """Return one line for a report, e.g. ``crank_rad: 120/120 within 4.8e-07 rad``."""
        return (
            f'{self.joint}: {self.matched}/{self.rows} within {self.tolerance_rad:.2g} rad; '
            f'worst {self.max_error_rad:.2g} rad'
        )


def nearest_distance(values: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """Distance from each of ``values`` to the nearest of ``reference`` (same unit).

    >>> nearest_distance([0.0, 1.4], [1.0, -0.5]).tolist()
    [0.5, 0.3999999999999999]
    """
    ref = np.sort(np.asarray(reference, dtype=np.float64))
    vals = np.asarray(values, dtype=np.float64)
    if ref.size == 0:
        return np.full(vals.shape, math.inf)
    right = np.clip(np.searchsorted(ref, vals), 0, ref.size - 1)
    left = np.clip(right - 1, 0, ref.size - 1)
    return np.asarray(np.minimum(np.abs(vals - ref[left]), np.abs(vals - ref[right])))


def encoder_tolerances(params: Mapping[str, Any], counts: float = 1.0) -> dict[str, float]:
    """Tolerance (rad) of each position column: ``counts`` of its encoder's resolution."""
    resolution = {
        joint: JointScaling.from_parameters(params, joint).resolution_rad
        for joint in set(POSITION_SOURCES.values())
    }
    return {column: counts * resolution[joint] for column, joint in POSITION_SOURCES.items()}


def log_positions(
    messages: Sequence[can.Message], params: Mapping[str, Any]
) -> dict[str, NDArray[np.float64]]:
    """Every position (rad) the log's TPDO1s carry, by column (``yaw_rad``, ``crank_rad``).

    Decoded with the drives' node ids and scaling (``drives.<joint>.*``); frames of the
    right id and the wrong length are skipped, as the state node refuses them.
    """
    positions: dict[str, list[float]] = {}
    for joint in ACTIVE_JOINTS:
        scaling = JointScaling.from_parameters(params, joint)
        wanted = cob_id(CobFunction.TPDO1, int(params[f'drives.{joint}.node_id']))
        values = positions.setdefault(f'{joint}_rad', [])
        for message in messages:
            if (
                message.arbitration_id != wanted
                or message.is_extended_id
                or message.is_remote_frame
            ):
                continue
            try:
                values.append(scaling.to_rad(decode_tpdo1(message.data).position_counts))
            except FrameError:
                continue
    return {column: np.asarray(values, dtype=np.float64) for column, values in positions.items()}


def positions_from_log(
    replayed: Table, positions: Mapping[str, ArrayLike], tolerances_rad: Mapping[str, float]
) -> dict[str, JointAgreement]:
    """Whether every replayed position is one a TPDO1 of the log carried (exactly).

    Timing cannot make a state node publish a position no TPDO1 carried; a decoding error
    or a foreign frame taken for a TPDO1 does. ``positions`` from :func:`log_positions`.
    """
    result = {}
    for column, reference in positions.items():
        tolerance = float(tolerances_rad[column])
        got = replayed[column]
        got = got[np.isfinite(got)]
        distance = nearest_distance(got, reference)
        matched = int(np.count_nonzero(distance <= tolerance))
        result[column] = JointAgreement(
            column,
            int(got.size),
            matched,
            float(distance.max()) if distance.size else math.nan,
            tolerance,
        )
    return result


def joint_state_agreement(
    recorded: Table,
    replayed: Table,
    tolerances_rad: Mapping[str, float],
) -> dict[str, JointAgreement]:
    """Compare each column of ``tolerances_rad`` (e.g. ``crank_rad``); NaN rows skipped."""
    result = {}
    for column, tolerance in tolerances_rad.items():
        wanted = recorded[column]
        wanted = wanted[np.isfinite(wanted)]
        got = replayed[column]
        got = got[np.isfinite(got)]
        distance = nearest_distance(wanted, got)
        result[column] = JointAgreement(
            column,
            int(wanted.size),
            int(np.count_nonzero(distance <= tolerance)),
            float(distance.max()) if distance.size else math.nan,
            float(tolerance),
        )
    return result

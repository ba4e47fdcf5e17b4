"""Scores of a recorded run: the cueing of its input, and how the platform followed.

``evaluation.json`` of a run folder holds

* ``cueing``: :func:`spheroplat_ros.core.runs.evaluation.evaluate` of the run's parameters
  over the recorded input (``vehicle.csv`` as a :class:`VehicleMotion`, from its first
  sample): per channel the perceived error, correlation, delay and false cues, and the
  workspace used;
* ``measured_cueing``: the same channels scored on what the platform really did:
  :func:`spheroplat_ros.core.runs.evaluation.evaluate_measured` of the measured joints
  (``joint_states.csv``) against the recorded input; its ``delay_s`` includes the whole
  chain (cueing, bus, drives);
* ``tracking``: the measured joints (``joint_states.csv``) against the setpoints
  (``setpoint.csv``, interpolated at the measured times): RMS and largest error (rad and
  deg) per joint, over the span both cover;
* ``measured``: what the platform really did: its largest tilt and yaw (deg) and the
  head centre's largest distance from its neutral point (mm) against ``limits.head_radius``.

>>> import numpy as np
>>> tracking_error(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.1, 0.2]),
...                np.array([0.5, 1.5]), np.array([0.06, 0.14]))['rms_rad']
0.01
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spheroplat_ros.core.motion.kinematics import (
    ACTIVE_JOINTS,
    LinkageGeometry,
    PlatformKinematics,
)
from spheroplat_ros.core.runs.run_folder import RunFolder, Table

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


def tracking_error(
    setpoint_time_s: FloatArray,
    setpoint: FloatArray,
    measured_time_s: FloatArray,
    measured: FloatArray,
) -> dict[str, Any]:
    """Measured minus setpoint (rad) where both exist: ``rms_rad``, ``max_abs_rad``, degrees."""
    finite = np.isfinite(measured)
    t, m = measured_time_s[finite], measured[finite]
    inside = (t >= setpoint_time_s[0]) & (t <= setpoint_time_s[-1]) if setpoint.size else t < 0
    if not np.any(inside):
        return {
            'samples': 0,
            'rms_rad': None,
            'max_abs_rad': None,
            'rms_deg': None,
            'max_abs_deg': None,
        }
    error = m[inside] - np.interp(t[inside], setpoint_time_s, setpoint)
    rms = float(np.sqrt(np.mean(error**2)))
    worst = float(np.max(np.abs(error)))
    return {
        'samples': int(error.size),
        'rms_rad': round(rms, 9),
        'max_abs_rad': round(worst, 9),
        'rms_deg': math.degrees(rms),
        'max_abs_deg': math.degrees(worst),
    }


def _motion_from_table(vehicle: Table, name: str) -> Any:
    from spheroplat_ros.core.runs.manoeuvres import VehicleMotion

    t = vehicle.time_s
    force = np.column_stack([vehicle[f'specific_force_{a}_mps2'] for a in 'xyz'])
    rate = np.column_stack([vehicle[f'angular_velocity_{a}_radps'] for a in 'xyz'])
    return VehicleMotion(
        name, 'recorded vehicle/imu of the run', t - t[0], force, rate, source='vehicle.csv'
    )


def measured_extremes(params: dict[str, Any], joints: Table, head: Table) -> dict[str, Any]:
    """Largest measured tilt and yaw (deg) and head deviation (mm), and the sphere's verdict."""
    kinematics = PlatformKinematics(LinkageGeometry.from_parameters(params))
    crank = joints['crank_rad']
    crank = crank[np.isfinite(crank)]
    radius_mm = 1000.0 * float(params['limits.head_radius'])
    deviation = head['deviation_m'][np.isfinite(head['deviation_m'])]
    worst_mm = 1000.0 * float(np.max(deviation)) if deviation.size else None
    return {
        'max_tilt_deg': (
            float(np.degrees(np.max(np.abs(kinematics.tilt(crank))))) if crank.size else None
        ),
        'max_yaw_deg': (
            float(np.degrees(np.nanmax(np.abs(joints['yaw_rad'])))) if len(joints) else None
        ),
        'max_head_deviation_mm': worst_mm,
        'head_radius_mm': radius_mm,
        'head_inside_sphere': None if worst_mm is None else bool(worst_mm <= radius_mm),
    }


def evaluate_run(folder: RunFolder) -> dict[str, Any]:
    """Score a run folder: ``cueing``, ``tracking`` and ``measured`` (see the module)."""
    from spheroplat_ros.core.runs import evaluation

    params = folder.read_parameters()
    tables = folder.read_tables()
    vehicle, setpoint = tables['vehicle'], tables['setpoint']
    joints, head = tables['joint_states'], tables['head_pose']
    scores: dict[str, Any] = {'cueing': None, 'measured_cueing': None}
    if len(vehicle) >= 2:
        motion = _motion_from_table(vehicle, folder.name)
        scores['cueing'] = evaluation.evaluate(params, motion).summary
        try:
            scores['measured_cueing'] = evaluation.evaluate_measured(
                params,
                motion,
                joints.time_s - vehicle.time_s[0],
                joints['yaw_rad'],
                joints['crank_rad'],
            )
        except (ValueError, IndexError) as exc:
            logger.warning('%s: no measured cueing scores: %s', folder.path, exc)
    else:
        logger.warning('%s: no vehicle input recorded, no cueing scores', folder.path)
    scores['tracking'] = {
        joint: tracking_error(
            setpoint.time_s, setpoint[f'{joint}_rad'], joints.time_s, joints[f'{joint}_rad']
        )
        for joint in ACTIVE_JOINTS
    }
    scores['measured'] = measured_extremes(params, joints, head)
    return scores

"""A small run folder synthesised from the kinematics core, for the animation and plot tests.

The platform follows a known motion (a yaw swing and a crank swing well inside the
limits), the setpoints lead it by a few samples, and the vehicle input is what such a
motion would cue: so every table is consistent with the geometry in platform.yaml.
"""

import math
import time

import numpy as np

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.physics import STANDARD_GRAVITY
from spheroplat_ros.core.runs.run_folder import BusInfo, RunFolder, RunManifest


def write_synthetic_run(
    path, duration_s: float = 2.0, rate_hz: float = 50.0, params_file=None
) -> RunFolder:
    params = load_parameters(params_file)
    kin = PlatformKinematics(LinkageGeometry.from_parameters(params))
    crank_lo, crank_hi = kin.crank_limits(0.8 * float(params['limits.tilt']))
    time_s = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    phase = 2.0 * math.pi * time_s / max(duration_s, 1e-3)
    yaw = 0.6 * np.sin(phase)
    crank = 0.9 * crank_hi * np.sin(2.0 * phase)
    crank = np.clip(crank, crank_lo, crank_hi)
    yaw_rate = np.gradient(yaw, time_s)
    crank_rate = np.gradient(crank, time_s)
    lead = 3  # setpoints run a few samples ahead of the measured joints
    tilt = kin.tilt(crank)
    folder = RunFolder(path)
    folder.write_parameters(params)
    folder.write_table(
        'vehicle',
        np.column_stack(
            [
                time_s,
                -STANDARD_GRAVITY * np.sin(tilt),
                2.0 * np.cos(phase),
                STANDARD_GRAVITY * np.cos(tilt),
                np.zeros_like(time_s),
                np.zeros_like(time_s),
                yaw_rate,
            ]
        ).tolist(),
    )
    folder.write_table(
        'setpoint',
        np.column_stack(
            [
                time_s,
                np.roll(yaw, -lead),
                np.roll(crank, -lead),
                np.roll(yaw_rate, -lead),
                np.roll(crank_rate, -lead),
            ]
        ).tolist(),
    )
    coupler, output = kin.passive_joints(crank)
    nan = np.full_like(time_s, math.nan)
    folder.write_table(
        'joint_states',
        np.column_stack(
            [
                time_s,
                yaw,
                crank,
                coupler,
                output,
                yaw_rate,
                crank_rate,
                nan,
                nan,
            ]
        ).tolist(),
    )
    head = kin.head_position(yaw, crank)
    folder.write_table(
        'head_pose',
        np.column_stack(
            [
                time_s,
                head,
                kin.chair_quaternion(yaw, crank),
                kin.head_deviation(crank),
            ]
        ).tolist(),
    )
    folder.write_manifest(
        RunManifest(
            name=folder.name,
            command='synthetic_run',
            start_time_unix_s=time.time(),
            bus=BusInfo('virtual', 'virtual', 'none'),
            input={'kind': 'synthetic'},
            durations_s={'drive': float(duration_s)},
            counts=folder.count_rows(),
        )
    )
    return folder

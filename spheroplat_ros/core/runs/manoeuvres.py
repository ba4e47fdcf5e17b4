"""Vehicle motion to cue: built-in manoeuvres and recorded drives from CSV.

A :class:`VehicleMotion` is a time series of the vehicle's specific force (m/s², gravity
included) and angular velocity (rad/s) in its body frame, REP 103 (FLU), at the head.

Built-in manoeuvres are synthesised from a planar path (speed v(t) and heading ψ(t),
1 kHz) with a body that pitches and rolls on its suspension (0.25 °/(m/s²) of pitch,
0.5 °/(m/s²) of roll, through a 1.5 Hz, ζ = 0.7 second-order response), so their ground
truth is exact: f = Rᵀ·(a + g·ẑ) with R = Rz(ψ)·Ry(θ)·Rx(φ), ω from the Euler rates.
They are sampled at 100 Hz like a simulator's IMU.

Recorded drives: :func:`load_drive` reads

* comma2k19's ``imu_100hz.csv`` (forward-right-down, gravity included, rad/s),
* the balzer82 car-PC log (an accelerometer that reads minus the specific force on
  FLU-like axes, the gyro in deg/s, the logger tilted ≈ 10° nose down: the mount's
  pitch and roll and the gyro bias are calibrated from the data itself, against the
  GPS speed, see :func:`calibrate_mount`),
* a generic CSV: ``t_s, fx_mps2, fy_mps2, fz_mps2[, wx_radps, wy_radps, wz_radps]`` in
  the frame of a named input convention (default ``rep103``).

>>> m = braking_stop()
>>> m.name, round(float(m.specific_force[:, 0].min()), 1)  # 3.5 m/s² and the dive
('braking', -3.7)
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from spheroplat_ros.core.cueing.filters import TransferFunction
from spheroplat_ros.core.cueing.input_conventions import (
    InputConvention,
    convention,
)
from spheroplat_ros.core.cueing.washout import VehicleSample
from spheroplat_ros.core.physics import STANDARD_GRAVITY

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: Rate of the synthesis grid and of the published samples, Hz.
SYNTHESIS_RATE = 1000.0
SAMPLE_RATE = 100.0
#: Suspension: static pitch and roll gradients (rad per m/s²) and the body's response.
PITCH_GRADIENT = math.radians(0.25)
ROLL_GRADIENT = math.radians(0.5)
SUSPENSION_FREQUENCY = 2.0 * math.pi * 1.5  # rad/s
SUSPENSION_DAMPING = 0.7


class DriveFormatError(ValueError):
    """A CSV whose columns are not one of the known formats."""


@dataclass(frozen=True)
class VehicleMotion:
    """A vehicle's motion in its FLU body frame, sampled at ``time`` (N,; s, from 0).

    ``specific_force`` (N, 3) in m/s² with gravity, ``angular_velocity`` (N, 3) in rad/s.
    """

    name: str
    description: str
    time: FloatArray
    specific_force: FloatArray
    angular_velocity: FloatArray
    source: str = 'built-in'
    notes: dict[str, float] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Length of the series, s."""
        return float(self.time[-1] - self.time[0])

    def held_at(
        self, time: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(specific force m/s², angular velocity rad/s) of the sample last before ``time`` s."""
        i = max(int(np.searchsorted(self.time, time + 1e-9, side='right')) - 1, 0)
        f, w = self.specific_force[i], self.angular_velocity[i]
        return (float(f[0]), float(f[1]), float(f[2])), (float(w[0]), float(w[1]), float(w[2]))

    def samples(self) -> Iterator[VehicleSample]:
        """Yield the series as :class:`VehicleSample`, one per row."""
        for t, f, w in zip(self.time, self.specific_force, self.angular_velocity, strict=True):
            yield VehicleSample(
                float(t),
                (float(f[0]), float(f[1]), float(f[2])),
                (float(w[0]), float(w[1]), float(w[2])),
            )


# --------------------------------------------------------------------------- synthesis
def _trapezoid(
    t: FloatArray, start: float, rise: float, hold: float, fall: float, peak: float
) -> FloatArray:
    """Return a piecewise-linear pulse: 0, ``peak`` after ``rise`` s, held, 0 after ``fall``."""
    knots = [start, start + rise, start + rise + hold, start + rise + hold + fall]
    return np.interp(t, knots, [0.0, peak, peak, 0.0], left=0.0, right=0.0)


def _smoothstep(s: FloatArray) -> FloatArray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _from_path(
    name: str, description: str, t: FloatArray, accel: FloatArray, yaw_rate: FloatArray, v0: float
) -> VehicleMotion:
    """Vehicle motion from longitudinal acceleration and yaw rate on a 1 kHz grid."""
    dt = 1.0 / SYNTHESIS_RATE
    speed = v0 + np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1]) * dt)])
    speed = np.maximum(speed, 0.0)
    accel = np.where((speed <= 0.0) & (accel < 0.0), 0.0, accel)  # standing: no braking force
    lateral = speed * yaw_rate  # centripetal, m/s², positive to the left
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) * dt)])
    body = TransferFunction(
        (SUSPENSION_FREQUENCY**2,),
        (1.0, 2.0 * SUSPENSION_DAMPING * SUSPENSION_FREQUENCY, SUSPENSION_FREQUENCY**2),
    )
    pitch = body.filter_series(-PITCH_GRADIENT * accel, dt)  # nose down when braking
    roll = body.filter_series(ROLL_GRADIENT * lateral, dt)  # outward in a turn
    pitch_rate, roll_rate = np.gradient(pitch, dt), np.gradient(roll, dt)
    sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
    # ω from ZYX Euler rates (ψ̇, θ̇, φ̇)
    w = np.stack(
        [
            roll_rate - yaw_rate * sp,
            pitch_rate * cr + yaw_rate * sr * cp,
            -pitch_rate * sr + yaw_rate * cr * cp,
        ],
        axis=1,
    )
    # f = (Ry(θ)·Rx(φ))ᵀ·(a_long, a_lat, g) in the heading frame
    fh = np.stack([accel, lateral, np.full_like(accel, STANDARD_GRAVITY)], axis=1)
    fy_pitch = np.stack(
        [cp * fh[:, 0] - sp * fh[:, 2], fh[:, 1], sp * fh[:, 0] + cp * fh[:, 2]], axis=1
    )  # Ry(θ)ᵀ
    f = np.stack(
        [
            fy_pitch[:, 0],
            cr * fy_pitch[:, 1] + sr * fy_pitch[:, 2],
            -sr * fy_pitch[:, 1] + cr * fy_pitch[:, 2],
        ],
        axis=1,
    )  # Rx(φ)ᵀ
    step = round(SYNTHESIS_RATE / SAMPLE_RATE)
    notes = {'max_speed_mps': float(speed.max()), 'heading_change_rad': float(heading[-1])}
    return VehicleMotion(name, description, t[::step] - t[0], f[::step], w[::step], notes=notes)


def _grid(duration: float) -> FloatArray:
    return np.arange(round(duration * SYNTHESIS_RATE) + 1) / SYNTHESIS_RATE


def braking_stop(speed: float = 16.0, deceleration: float = 3.5) -> VehicleMotion:
    """Cruise at ``speed`` (m/s), brake at ``deceleration`` (m/s²) to a standstill, wait."""
    rise, fall = 0.4, 0.3
    hold = speed / deceleration - (rise + fall) / 2.0
    t = _grid(2.0 + rise + hold + fall + 8.0)
    accel = _trapezoid(t, 2.0, rise, hold, fall, -deceleration)
    return _from_path(
        'braking',
        f'braking stop from {speed:g} m/s at {deceleration:g} m/s²',
        t,
        accel,
        np.zeros_like(t),
        speed,
    )


def acceleration(peak: float = 2.5) -> VehicleMotion:
    """Pull away from standstill at up to ``peak`` m/s², fading as the speed rises."""
    t = _grid(16.0)
    accel = _trapezoid(t, 2.0, 0.5, 4.0, 1.5, peak)
    return _from_path(
        'acceleration',
        f'acceleration from standstill at {peak:g} m/s²',
        t,
        accel,
        np.zeros_like(t),
        0.0,
    )


def _lane_change_rate(
    t: FloatArray, start: float, duration: float, offset: float, speed: float
) -> FloatArray:
    s = (t - start) / duration
    inside = (s >= 0.0) & (s <= 1.0)
    heading_peak = 2.0 * offset / (speed * duration)  # ψ = ψmax (1 - cos 2πs) / 2
    return np.where(inside, heading_peak * math.pi / duration * np.sin(2.0 * math.pi * s), 0.0)


def lane_change(speed: float = 20.0, offset: float = 3.5, duration: float = 4.0) -> VehicleMotion:
    """One lane change of ``offset`` m to the left over ``duration`` s at ``speed`` m/s."""
    t = _grid(2.0 + duration + 6.0)
    rate = _lane_change_rate(t, 2.0, duration, offset, speed)
    return _from_path(
        'lane_change',
        f'lane change {offset:g} m left in {duration:g} s at {speed:g} m/s',
        t,
        np.zeros_like(t),
        rate,
        speed,
    )


def _slalom_rate(
    t: FloatArray, start: float, speed: float, amplitude: float, frequency: float, periods: int
) -> FloatArray:
    """Return the yaw rate of a slalom: heading ψ = ψa·sin(2πft) with ψa = 2πf·A/v.

    The rate is eased in and out over half a period so that the steering never steps.
    """
    length = periods / frequency
    s = t - start
    ramp = 0.5 / frequency
    envelope = _smoothstep(s / ramp) * _smoothstep((length - s) / ramp)
    heading_amplitude = 2.0 * math.pi * frequency * amplitude / speed
    rate = (
        envelope
        * heading_amplitude
        * 2.0
        * math.pi
        * frequency
        * np.cos(2.0 * math.pi * frequency * s)
    )
    return np.where((s >= 0.0) & (s <= length), rate, 0.0)


def slalom(
    speed: float = 12.0, amplitude: float = 1.0, frequency: float = 0.25, periods: int = 3
) -> VehicleMotion:
    """Slalom: ±``amplitude`` m at ``frequency`` Hz for ``periods`` at ``speed`` m/s."""
    t = _grid(2.0 + periods / frequency + 4.0)
    rate = _slalom_rate(t, 2.0, speed, amplitude, frequency, periods)
    return _from_path(
        'slalom',
        f'slalom ±{amplitude:g} m at {frequency:g} Hz, {speed:g} m/s',
        t,
        np.zeros_like(t),
        rate,
        speed,
    )


def steady_turn(speed: float = 15.0, radius: float = 60.0) -> VehicleMotion:
    """Left turn of ``radius`` m at ``speed`` m/s: 2 s clothoid in, 10 s held, 2 s out."""
    t = _grid(2.0 + 2.0 + 10.0 + 2.0 + 6.0)
    rate = _trapezoid(t, 2.0, 2.0, 10.0, 2.0, speed / radius)
    return _from_path(
        'steady_turn',
        f'steady turn R = {radius:g} m at {speed:g} m/s ({speed**2 / radius:.2f} m/s²)',
        t,
        np.zeros_like(t),
        rate,
        speed,
    )


def demo_drive() -> VehicleMotion:
    """Pull away, cruise, change lane, slalom, brake to a stop: 60 s chaining the manoeuvres.

    The demo publishes it as sensor_msgs/Imu; the speeds join up (12.5 m/s cruise).
    """
    t = _grid(60.0)
    accel = _trapezoid(t, 2.0, 0.5, 4.0, 1.5, 2.5)  # 0 -> 12.5 m/s by 8 s
    cruise = 2.5 * (0.25 + 4.0 + 0.75)
    rate = _lane_change_rate(t, 12.0, 4.0, 3.5, cruise)
    rate = rate + _slalom_rate(t, 22.0, cruise, 1.0, 0.25, 3)
    decel, rise, fall = 3.0, 0.4, 0.3
    hold = cruise / decel - (rise + fall) / 2.0
    accel = accel + _trapezoid(t, 42.0, rise, hold, fall, -decel)
    return _from_path(
        'demo_drive', 'pull away, lane change, slalom, braking stop', t, accel, rate, 0.0
    )


def step(peak: float = 2.0, speed: float = 5.0, hold: float = 8.0) -> VehicleMotion:
    """Step ``peak`` m/s² forward (0.05 s rise) held ``hold`` s from ``speed`` m/s, then off."""
    t = _grid(2.0 + hold + 0.1 + 8.0)
    accel = _trapezoid(t, 2.0, 0.05, hold, 0.05, peak)
    return _from_path(
        'step', f'step of {peak:g} m/s² for {hold:g} s', t, accel, np.zeros_like(t), speed
    )


#: Multi-sine components: (frequency Hz, longitudinal amplitude m/s², yaw-rate amplitude rad/s).
MULTI_SINE = (
    (0.05, 0.8, 0.04),
    (0.11, 0.6, 0.05),
    (0.23, 0.5, 0.06),
    (0.47, 0.4, 0.04),
    (0.97, 0.3, 0.02),
)


def multi_sine(speed: float = 15.0, duration: float = 40.0) -> VehicleMotion:
    """Sum of :data:`MULTI_SINE` in f_x and ω_z at ``speed`` m/s, eased in and out over 2 s."""
    t = _grid(2.0 + duration + 4.0)
    s = t - 2.0
    envelope = _smoothstep(s / 2.0) * _smoothstep((duration - s) / 2.0)
    envelope = np.where((s >= 0.0) & (s <= duration), envelope, 0.0)
    accel = np.zeros_like(t)
    rate = np.zeros_like(t)
    for k, (frequency, amplitude, yaw_amplitude) in enumerate(MULTI_SINE):
        phase = 2.0 * math.pi * frequency * s + 0.7 * k * k  # spread phases (Schroeder-like)
        accel += amplitude * np.sin(phase)
        rate += yaw_amplitude * np.cos(phase)
    return _from_path(
        'multi_sine',
        f'multi-sine in f_x and ω_z, 0.05-1 Hz, at {speed:g} m/s',
        t,
        envelope * accel,
        envelope * rate,
        speed,
    )


#: ISO 3888-1:2018 double lane change: section lengths (m) and the lateral offset (m).
ISO_3888_1_SECTIONS = (15.0, 30.0, 25.0, 25.0, 15.0)
ISO_3888_1_OFFSET = 3.5


def double_lane_change(speed: float = 80.0 / 3.6) -> VehicleMotion:
    """ISO 3888-1 double lane change at ``speed`` m/s (80 km/h).

    Sections: 15 m entry lane, 30 m change, 25 m side lane, 25 m change back, 15 m exit;
    the path's offset is a cosine blend over each change (its heading zero at the
    sections' ends), driven at constant speed.
    """
    entry, change, side, back, exit_ = ISO_3888_1_SECTIONS
    lead = 2.0 * speed  # 2 s straight before the entry lane
    total = lead + entry + change + side + back + exit_ + 4.0 * speed
    t = _grid(total / speed)
    x = speed * t
    x1 = lead + entry  # the first change starts
    x3 = x1 + change + side  # the change back starts

    def blend_slope(x: FloatArray, start: float, length: float) -> FloatArray:
        u = (x - start) / length
        inside = (u >= 0.0) & (u <= 1.0)
        return np.where(inside, 0.5 * math.pi / length * np.sin(math.pi * u), 0.0)

    slope = ISO_3888_1_OFFSET * (blend_slope(x, x1, change) - blend_slope(x, x3, back))
    heading = np.arctan(slope)
    rate = np.gradient(heading, 1.0 / SYNTHESIS_RATE)
    return _from_path(
        'double_lane_change',
        f'ISO 3888-1 double lane change ({ISO_3888_1_OFFSET:g} m) at {speed * 3.6:g} km/h',
        t,
        np.zeros_like(t),
        rate,
        speed,
    )


#: The built-in manoeuvres by name (the evaluation's and the CLI's ``--manoeuvre``).
MANOEUVRES: dict[str, Callable[[], VehicleMotion]] = {
    'braking': braking_stop,
    'acceleration': acceleration,
    'lane_change': lane_change,
    'slalom': slalom,
    'steady_turn': steady_turn,
    'demo_drive': demo_drive,
    'step': step,
    'multi_sine': multi_sine,
    'double_lane_change': double_lane_change,
}
#: The recorded drives of the standard comparison, relative to the shared data folder
#: (``../shared/extdata`` beside the repository).
RECORDED_DRIVES = (
    'vehicle_motion/comma2k19_example/imu_100hz.csv',
    'vehicle_motion/balzer82_carpc/2014-03-26-000-Data.csv',
)


def manoeuvre(name: str) -> VehicleMotion:
    """Return the built-in manoeuvre ``name`` (see :data:`MANOEUVRES`)."""
    try:
        return MANOEUVRES[name]()
    except KeyError:
        raise KeyError(f'unknown manoeuvre {name!r}; known: {", ".join(MANOEUVRES)}') from None


# --------------------------------------------------------------------------- CSV
COMMA2K19_COLUMNS = (
    't_s',
    'acc_fwd_mps2',
    'acc_right_mps2',
    'acc_down_mps2',
    'gyro_fwd_radps',
    'gyro_right_radps',
    'gyro_down_radps',
)
BALZER82_COLUMNS = ('millis', 'ax', 'ay', 'az', 'rollrate', 'pitchrate', 'yawrate', 'speed')
GENERIC_FORCE = ('t_s', 'fx_mps2', 'fy_mps2', 'fz_mps2')
GENERIC_RATES = ('wx_radps', 'wy_radps', 'wz_radps')


def _read_columns(path: Path) -> dict[str, FloatArray]:
    with path.open(newline='') as handle:
        reader = csv.reader(handle)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise DriveFormatError(f'{path}: empty file') from None
        rows = [row for row in reader if row and len(row) == len(header)]
    table = np.array([[_number(v) for v in row] for row in rows], dtype=np.float64)
    if table.size == 0:
        raise DriveFormatError(f'{path}: no data rows')
    return {name: table[:, j] for j, name in enumerate(header)}


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def _convert(
    conv: InputConvention, linear: FloatArray, angular: FloatArray | None
) -> tuple[FloatArray, FloatArray]:
    f = np.empty_like(linear)
    w = np.zeros_like(linear)
    for i in range(linear.shape[0]):
        fi, wi = conv.to_flu(tuple(linear[i]), None if angular is None else tuple(angular[i]))
        f[i] = fi
        if wi is not None:
            w[i] = wi
    return f, w


def _clean(time: FloatArray, *columns: FloatArray) -> tuple[FloatArray, ...]:
    """Drop rows with a NaN and rows whose time does not increase; time from 0."""
    ok = np.isfinite(time)
    for c in columns:
        ok &= np.all(np.isfinite(c.reshape(len(time), -1)), axis=1)
    time = time[ok]
    columns = tuple(c[ok] for c in columns)
    keep = np.concatenate([[True], np.diff(time) > 0.0])
    keep &= time >= np.maximum.accumulate(time)
    dropped = int(np.count_nonzero(~ok)) + int(np.count_nonzero(~keep))
    if dropped:
        logger.info('dropped %d rows (NaN or non-increasing time)', dropped)
    return (time[keep] - time[keep][0], *(c[keep] for c in columns))


def load_drive(path: str | Path, convention_name: str | None = None) -> VehicleMotion:
    """Load a recorded drive from CSV (format detected from its header); see the module.

    ``convention_name`` is the input convention of a generic CSV (default ``rep103``); the
    two known recordings have their own (``comma2k19``, ``balzer82``) unless it is given.
    """
    path = Path(path)
    cols = _read_columns(path)
    names = set(cols)
    if set(COMMA2K19_COLUMNS) <= names:
        conv = convention(convention_name or 'comma2k19')
        linear = np.stack([cols[c] for c in COMMA2K19_COLUMNS[1:4]], axis=1)
        angular = np.stack([cols[c] for c in COMMA2K19_COLUMNS[4:7]], axis=1)
        t, linear, angular = _clean(cols['t_s'], linear, angular)
        f, w = _convert(conv, linear, angular)
        return VehicleMotion(
            'comma2k19',
            'comma2k19 highway segment (RAV4, CA-280), 60 s',
            t,
            f,
            w,
            source=str(path),
        )
    if set(BALZER82_COLUMNS) <= names:
        conv = convention(convention_name or 'balzer82')
        linear = np.stack([cols[c] for c in ('ax', 'ay', 'az')], axis=1)
        angular = np.stack([cols[c] for c in ('rollrate', 'pitchrate', 'yawrate')], axis=1)
        millis, linear, angular, speed = _clean(
            cols['millis'], linear, angular, cols['speed'] / 3.6
        )
        t = millis / 1000.0
        f, w = _convert(conv, linear, angular)
        f, w, notes = calibrate_mount(t, f, w, speed)
        return VehicleMotion(
            'balzer82',
            'balzer82 car-PC urban drive, 216 s',
            t,
            f,
            w,
            source=str(path),
            notes=notes,
        )
    if set(GENERIC_FORCE) <= names:
        conv = convention(convention_name or 'rep103')
        linear = np.stack([cols[c] for c in GENERIC_FORCE[1:]], axis=1)
        has_rates = set(GENERIC_RATES) <= names
        angular = (
            np.stack([cols[c] for c in GENERIC_RATES], axis=1)
            if has_rates
            else np.zeros_like(linear)
        )
        t, linear, angular = _clean(cols['t_s'], linear, angular)
        f, w = _convert(conv, linear, angular if has_rates else None)
        return VehicleMotion(
            path.stem, f'recorded drive {path.name} ({conv.name})', t, f, w, source=str(path)
        )
    raise DriveFormatError(
        f'{path}: unknown columns {sorted(names)}; a generic CSV needs '
        f'{", ".join(GENERIC_FORCE)} and optionally {", ".join(GENERIC_RATES)}'
    )


def calibrate_mount(
    t: FloatArray, f: FloatArray, w: FloatArray, speed: FloatArray, still_speed: float = 0.5
) -> tuple[FloatArray, FloatArray, dict[str, float]]:
    """Level a tilted logger and remove its gyro bias, from the data and the GPS speed.

    * mount pitch α: the rotation about y after which the mean forward specific force
      equals the mean GPS acceleration (v_end - v_start)/T: an integral, so the GPS
      speed is never differentiated, and zero mean road grade is assumed;
    * mount roll β: the rotation about x after which the mean lateral force equals the
      mean centripetal v·ω_z (from the GPS speed and the gyro's yaw rate);
    * gyro bias, in the levelled frame: in roll and pitch the mean over the drive (those
      angles stay bounded, so their true rates average to zero), in yaw the mean while
      standing (``speed`` < ``still_speed`` m/s: the car does not turn then).

    Returns the levelled (f, ω) and the calibration (``mount_pitch_rad``, ...).
    """
    still = speed < still_speed
    enough_still = np.count_nonzero(still) >= 10

    def yaw_bias(rates: FloatArray) -> float:
        return float(rates[still, 2].mean()) if enough_still else 0.0

    duration = float(t[-1] - t[0])
    target_x = float(speed[-1] - speed[0]) / duration
    pitch = _solve_mean_rotation(float(f[:, 0].mean()), float(f[:, 2].mean()), target_x)
    rot_pitch = np.array(
        [
            [math.cos(pitch), 0.0, math.sin(pitch)],
            [0.0, 1.0, 0.0],
            [-math.sin(pitch), 0.0, math.cos(pitch)],
        ]
    )
    f1, w1 = f @ rot_pitch.T, w @ rot_pitch.T
    target_y = float(np.mean(speed * (w1[:, 2] - yaw_bias(w1))))
    roll = _solve_mean_rotation(float(f1[:, 1].mean()), -float(f1[:, 2].mean()), target_y)
    rot_roll = np.array(
        [
            [1.0, 0.0, 0.0],
            [0.0, math.cos(roll), -math.sin(roll)],
            [0.0, math.sin(roll), math.cos(roll)],
        ]
    )
    f2, w2 = f1 @ rot_roll.T, w1 @ rot_roll.T
    # gyro bias in the vehicle frame: roll and pitch stay bounded over a drive, so their
    # true rates average to zero; the yaw rate's bias is its mean while standing
    bias = np.array([w2[:, 0].mean(), w2[:, 1].mean(), yaw_bias(w2)])
    notes = {
        'mount_pitch_rad': pitch,
        'mount_roll_rad': roll,
        'gyro_bias_x_radps': float(bias[0]),
        'gyro_bias_y_radps': float(bias[1]),
        'gyro_bias_z_radps': float(bias[2]),
        'still_samples': float(np.count_nonzero(still)),
    }
    return f2, w2 - bias, notes


def _solve_mean_rotation(a: float, b: float, target: float) -> float:
    """Smallest angle α with a·cos α + b·sin α = target (rad)."""
    radius = math.hypot(a, b)
    phase = math.atan2(b, a)
    spread = math.acos(max(-1.0, min(1.0, target / radius)))
    options = [
        math.remainder(phase + spread, 2 * math.pi),
        math.remainder(phase - spread, 2 * math.pi),
    ]
    return min(options, key=abs)

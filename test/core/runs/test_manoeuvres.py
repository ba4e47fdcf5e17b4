"""Built-in manoeuvres against their kinematic ground truth; recorded drives and CSV quirks."""

import math

import numpy as np
import pytest
from scipy.signal import savgol_filter

from spheroplat_ros.core.physics import STANDARD_GRAVITY
from spheroplat_ros.core.runs.manoeuvres import (
    MANOEUVRES,
    DriveFormatError,
    VehicleMotion,
    acceleration,
    braking_stop,
    demo_drive,
    lane_change,
    load_drive,
    manoeuvre,
    steady_turn,
)

from conftest import EXTDATA

G = STANDARD_GRAVITY
VEHICLE_MOTION = EXTDATA / 'vehicle_motion'
COMMA = VEHICLE_MOTION / 'comma2k19_example'
BALZER = VEHICLE_MOTION / 'balzer82_carpc' / '2014-03-26-000-Data.csv'


def _level_acceleration(m):
    """Undo the body's roll and pitch: integrate the ZYX Euler rates from ω (a round trip
    of the synthesis), rotate f back to the heading frame and remove gravity."""
    roll = pitch = 0.0
    out = np.empty_like(m.specific_force)
    previous = 0.0
    for k, (t, f, w) in enumerate(zip(m.time, m.specific_force, m.angular_velocity, strict=True)):
        dt = t - previous
        previous = t
        if k:
            p, q, r = w
            roll += dt * (p + (q * math.sin(roll) + r * math.cos(roll)) * math.tan(pitch))
            pitch += dt * (q * math.cos(roll) - r * math.sin(roll))
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        out[k] = ry @ rx @ f - (0.0, 0.0, G)
    return out


def _integral(motion, values):
    return float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(motion.time)))


@pytest.mark.parametrize('name', sorted(MANOEUVRES))
def test_every_manoeuvre_starts_and_ends_at_rest_or_cruise(name):
    m = manoeuvre(name)
    assert m.specific_force.shape == m.angular_velocity.shape == (m.time.size, 3)
    assert np.all(np.isfinite(m.specific_force)) and np.all(np.isfinite(m.angular_velocity))
    assert np.all(np.diff(m.time) > 0)
    for k in (0, -1):
        np.testing.assert_allclose(m.specific_force[k], (0.0, 0.0, G), atol=0.02)
        np.testing.assert_allclose(m.angular_velocity[k], 0.0, atol=1e-3)


def test_braking_decelerates_from_its_speed_to_a_stop():
    m = braking_stop(speed=16.0, deceleration=3.5)
    level = _level_acceleration(m)
    assert _integral(m, level[:, 0]) == pytest.approx(-16.0, rel=0.01)  # the speed lost
    assert level[:, 0].min() == pytest.approx(-3.5, abs=0.02)
    # the dive adds gravity's component: the occupant feels more than the deceleration
    assert m.specific_force[:, 0].min() < level[:, 0].min()
    # dive: nose down (positive pitch rate) at the onset of braking
    onset = (m.time > 2.0) & (m.time < 2.6)
    assert m.angular_velocity[onset, 1].max() > 0.0
    assert m.notes['max_speed_mps'] == pytest.approx(16.0)


def test_acceleration_pulls_away_to_its_speed():
    m = acceleration(peak=2.5)
    level = _level_acceleration(m)
    assert _integral(m, level[:, 0]) == pytest.approx(m.notes['max_speed_mps'], rel=0.01)
    assert level[:, 0].max() == pytest.approx(2.5, abs=0.02)


def test_steady_turn_has_the_centripetal_force_and_yaw_rate_of_its_radius():
    speed, radius = 15.0, 60.0
    m = steady_turn(speed, radius)
    held = (m.time > 5.0) & (m.time < 13.0)
    level = _level_acceleration(m)
    # left turn: force and rate positive (REP 103: y left, z up)
    assert np.mean(level[held, 1]) == pytest.approx(speed**2 / radius, rel=0.01)
    # the body rolls outward, so the occupant feels more than the centripetal force
    assert np.mean(m.specific_force[held, 1]) > speed**2 / radius
    assert np.mean(m.angular_velocity[held, 2]) == pytest.approx(speed / radius, rel=0.02)
    assert m.notes['heading_change_rad'] == pytest.approx(speed / radius * 12.0, rel=1e-3)
    # the body rolls outward: right side down, positive roll, while rolling in
    entry = (m.time > 2.0) & (m.time < 3.0)
    assert m.angular_velocity[entry, 0].max() > 0.0


def test_lane_change_moves_left_by_its_offset_and_comes_back_to_its_heading():
    m = lane_change(speed=20.0, offset=3.5, duration=4.0)
    assert abs(m.notes['heading_change_rad']) < 1e-9
    lateral = _level_acceleration(m)[:, 1]  # v·ψ̇ ≈ ÿ (small angles)
    dt = np.diff(m.time, prepend=0.0)
    offset = np.sum(np.cumsum(lateral * dt) * dt)
    assert offset == pytest.approx(3.5, rel=0.03)


def test_demo_drive_chains_the_manoeuvres_and_stops():
    m = demo_drive()
    assert m.duration == pytest.approx(60.0)
    level = _level_acceleration(m)
    assert _integral(m, level[:, 0]) == pytest.approx(0.0, abs=0.05)  # standstill to standstill
    assert m.specific_force[:, 1].max() > 1.0 and m.specific_force[:, 1].min() < -1.0


def test_comma2k19_is_read_in_flu_with_gravity_and_matches_the_can_speed():
    m = load_drive(COMMA / 'imu_100hz.csv')
    assert m.time.size == 6256
    assert np.mean(m.specific_force[:, 2]) == pytest.approx(9.66, abs=0.05)  # +g up
    speed = np.genfromtxt(COMMA / 'can_speed_wheels.csv', delimiter=',', names=True)
    grid = np.arange(1.0, 59.0, 0.01)
    v = savgol_filter(np.interp(grid, speed['t_s'], speed['car_speed_mps']), 101, 2)
    dv = np.gradient(v, 0.01)
    fx = savgol_filter(np.interp(grid, m.time, m.specific_force[:, 0]), 101, 2)
    # the independent check the data's notes suggest: forward force follows dv/dt
    # (offset by the road's grade, which is a real force on the occupant)
    assert np.corrcoef(fx, dv)[0, 1] > 0.85


def test_balzer82_is_levelled_and_calibrated_against_its_gps():
    m = load_drive(BALZER)
    assert m.time.size == 10800
    assert m.duration == pytest.approx(216.0, abs=0.1)
    # the logger's ≈ 10° nose-down mount found from the data
    assert math.degrees(m.notes['mount_pitch_rad']) == pytest.approx(10.6, abs=1.0)
    assert abs(math.degrees(m.notes['mount_roll_rad'])) < 5.0
    raw = np.genfromtxt(BALZER, delimiter=',', names=True)
    t = (raw['millis'] - raw['millis'][0]) / 1000.0
    # right turns (course increases) have negative yaw rate in FLU, left turns positive
    for start, end in [(20, 32), (36, 48), (112, 124), (140, 152)]:
        i, j = np.searchsorted(t, start), np.searchsorted(t, end)
        course = math.remainder(math.radians(raw['course'][j] - raw['course'][i]), 2 * math.pi)
        turned = _window_integral(m, 2, start, end)
        assert turned == pytest.approx(-course, rel=0.25)
        # and the lateral force points into the turn: to the right (negative) in a right turn
        held = (m.time > start + 4) & (m.time < end - 4)
        assert np.sign(np.mean(m.specific_force[held, 1])) == np.sign(-course)
    # at rest the specific force is +g up after levelling
    assert np.mean(m.specific_force[:, 2]) == pytest.approx(G, abs=0.1)


def _window_integral(m, column, start, end):
    inside = (m.time >= start) & (m.time <= end)
    w = m.angular_velocity[inside, column]
    return float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(m.time[inside])))


def test_generic_csv_round_trip_in_a_named_convention(tmp_path):
    truth = lane_change()
    path = tmp_path / 'drive.csv'
    # written as AirSim would send it: forward-right-down
    frd = np.array([1.0, -1.0, -1.0])
    rows = np.column_stack([truth.time, truth.specific_force * frd, truth.angular_velocity * frd])
    header = 't_s,fx_mps2,fy_mps2,fz_mps2,wx_radps,wy_radps,wz_radps'
    np.savetxt(path, rows, delimiter=',', header=header, comments='', fmt='%.12g')
    loaded = load_drive(path, 'airsim')
    np.testing.assert_allclose(loaded.specific_force, truth.specific_force, atol=1e-9)
    np.testing.assert_allclose(loaded.angular_velocity, truth.angular_velocity, atol=1e-9)


def test_generic_csv_quirks_nan_rows_repeated_times_and_missing_rates(tmp_path):
    path = tmp_path / 'messy.csv'
    path.write_text(
        't_s,fx_mps2,fy_mps2,fz_mps2\n'
        '10.0,0.1,0,9.8\n'
        '10.1,nan,0,9.8\n'  # a NaN row: dropped
        '10.2,0.3,0,9.8\n'
        '10.2,0.4,0,9.8\n'  # a repeated time: dropped
        '10.15,0.5,0,9.8\n'  # time going back: dropped
        '10.3,0.6,0,9.8\n'
        'garbage\n'  # a short row: ignored
    )
    m = load_drive(path)
    np.testing.assert_allclose(m.time, [0.0, 0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(m.specific_force[:, 0], [0.1, 0.3, 0.6])
    assert np.all(m.angular_velocity == 0.0)
    assert isinstance(m, VehicleMotion)


def test_unknown_columns_are_refused_with_the_expected_ones(tmp_path):
    path = tmp_path / 'odd.csv'
    path.write_text('time,accel\n0,1\n')
    with pytest.raises(DriveFormatError, match='fx_mps2'):
        load_drive(path)

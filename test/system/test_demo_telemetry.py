"""``spheroplat demo --input udp:f1_22:PORT``: a game's live telemetry drives the platform.

The game is this test: F1 22 motion packets, built with ``f1-22-telemetry``'s
structures (test/f1_22_packets.py), sent at 60 Hz to the demo's UDP port for the whole
run, the drive starting once the bridge listens. The player (car 2) accelerates at
2 m/s² through a steady left turn (0.3 rad/s).
The demo starts ``telemetry_bridge`` as one more process of the chain once the platform
is up; the run folder records what it published, and the platform turns with the turn
(the yaw washout: yaw up) and tilts back for the forward force (tilt coordination).
"""

import math
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from f1_22_packets import DT, car_state, f1_packet

from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.physics import STANDARD_GRAVITY
from spheroplat_ros.core.runs.run_folder import RunFolder

from conftest import REPO_ROOT, free_udp_port, fresh_domain_env

DRIVE_S = 6.0  # s of telemetry, from the bridge's first sample
COMMAND_TIMEOUT_S = 300  # a guard against a hang, not a timing check
ACCEL, RATE, SPEED0 = 2.0, 0.3, 10.0  # m/s², rad/s (left), m/s
PLAYER = 2


def _game(port, stop):
    """Send the player's drive at 60 Hz until ``stop``; its clock runs once heard.

    The drive starts over while nobody listens (loopback answers a datagram to a closed
    port with ICMP port unreachable, raised on a connected socket's next send), so the
    car is where the test expects it, whenever the demo's bridge comes up.
    """
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.connect(('127.0.0.1', port))
    i, tick = 0, time.monotonic()
    while not stop.is_set():
        t = i * DT
        cars = {PLAYER: car_state(RATE * t, SPEED0 + ACCEL * t)}
        try:
            sender.send(f1_packet(1.0 + t, cars, player=PLAYER))
            i += 1
        except ConnectionRefusedError:
            i = 0  # nobody listened to the last one: start over
        tick += DT
        time.sleep(max(0.0, tick - time.monotonic()))
    sender.close()


@pytest.fixture(scope='module')
def live_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo_udp') / 'run'
    port = free_udp_port()
    stop = threading.Event()
    game = threading.Thread(target=_game, args=(port, stop), daemon=True)
    game.start()
    try:
        result = subprocess.run(
            [
                sys.executable,
                '-m',
                'spheroplat_ros.cli.main',
                'demo',
                '--input',
                f'udp:f1_22:{port}',
                '--duration',
                str(DRIVE_S),
                '--no-animation',
                '--out',
                str(out),
            ],
            env=fresh_domain_env(),
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=COMMAND_TIMEOUT_S,
            check=False,
        )
    finally:
        stop.set()
        game.join(5.0)
    assert result.returncode == 0, result.stdout + result.stderr
    return RunFolder(out, create=False), result


def test_the_demo_says_it_listens_to_the_game(live_run):
    folder, result = live_run
    assert 'drive: live f1_22 telemetry on UDP 127.0.0.1:' in result.stdout
    manifest = folder.read_manifest()
    assert manifest.input['kind'] == 'udp' and manifest.input['name'] == 'f1_22'
    assert manifest.extra['processes']['returncodes']['telemetry_bridge'] == 0
    assert (
        'telemetry bridge: f1_22 on UDP 127.0.0.1:'
        in (folder.path / 'logs' / 'telemetry_bridge.log').read_text()
    )


def test_the_recorded_vehicle_is_the_player_s_turn(live_run):
    folder, _ = live_run
    vehicle = folder.read_table('vehicle')
    assert len(vehicle) > 60  # a second at 60 Hz at least
    fx, fy, fz = (vehicle[f'specific_force_{a}_mps2'] for a in 'xyz')
    wz = vehicle['angular_velocity_z_radps']
    np.testing.assert_allclose(fx, ACCEL, atol=0.02)
    np.testing.assert_allclose(fz, STANDARD_GRAVITY, atol=0.02)
    np.testing.assert_allclose(wz, RATE, atol=5e-3)
    # v·Ω to the left, v the car's speed: from SPEED0 on, and growing (the car
    # accelerates). Not its slope against the rows' stamps: those are the bridge's
    # arrival times, and this test's game thread, beside a busy loop, sent late and then
    # caught up (seen: 0.45 m/s³ against 0.6 over the stamps, the values all right).
    speed = fy / wz  # m/s, to ±0.05 (the packet's g-forces are rounded)
    assert np.all(speed > SPEED0 - 0.2)
    quarter = len(speed) // 4
    gain = np.mean(speed[-quarter:]) - np.mean(speed[:quarter])
    assert gain > ACCEL * 1.0  # m/s: a second of the game's drive at least, between them


def test_the_platform_turns_with_the_left_turn_and_tilts_back(live_run):
    folder, _ = live_run
    params = folder.read_parameters()
    setpoint, joints = folder.read_table('setpoint'), folder.read_table('joint_states')
    kinematics = PlatformKinematics(LinkageGeometry.from_parameters(params))
    for table in (setpoint, joints):
        yaw = np.asarray(table['yaw_rad'])
        # Every row: the table runs on after the drive, while the chair returns to
        # neutral (its last rows are at 0 when the stop takes longer than the return).
        tilt = np.array([float(kinematics.tilt(c)) for c in table['crank_rad']])
        assert np.nanmax(yaw) > math.radians(1.0)  # turned left with the car
        assert np.nanmin(yaw) > -1e-3  # never the wrong way
        assert np.nanmin(tilt) < -math.radians(1.0)  # back for the forward force
        assert np.nanmax(tilt) < 1e-3  # never forward
    assert folder.has('evaluation.json')

"""`spheroplat demo` end to end, shortened: the whole chain in one process leaves a run
folder whose measured joints follow the setpoints, with a plot, scores and an animation,
and whose CAN log replayed to a state node reproduces the recorded joint states."""

import json
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

from spheroplat_ros.core.can_log import read_can_log
from spheroplat_ros.core.joint_scaling import JointScaling
from spheroplat_ros.core.platform_state import PlatformStateTracker
from spheroplat_ros.core.run_folder import RunFolder

from conftest import REPO_ROOT, fresh_domain_env

DRIVE_S = 4.0
COMMAND_TIMEOUT_S = 300  # a guard against a hang, not a timing check


def _spheroplat(args, env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'spheroplat_ros.cli.main', *args], env=env,
                          cwd=REPO_ROOT, capture_output=True, text=True,
                          timeout=COMMAND_TIMEOUT_S, check=False)


@pytest.fixture(scope='module')
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo') / 'run'
    result = _spheroplat(['demo', '--duration', str(DRIVE_S), '--out', str(out),
                          '--fps', '4'], fresh_domain_env())
    assert result.returncode == 0, result.stdout + result.stderr
    return RunFolder(out, create=False), result


def test_the_demo_says_which_bus_and_where_the_run_folder_is(demo_run):
    folder, result = demo_run
    assert result.stdout.startswith('CAN bus: ')
    kind = folder.read_manifest().bus.kind
    expected = {'virtual': 'python-can virtual bus', 'vcan0': 'SocketCAN vcan0'}[kind]
    assert expected in result.stdout.splitlines()[0]
    assert f'run folder: {folder.path}' in result.stdout
    assert 'demo [' in result.stderr  # the progress line


def test_the_run_folder_has_everything(demo_run):
    folder, _ = demo_run
    for name in ('run.json', 'params.yaml', 'can.log', 'vehicle.csv', 'setpoint.csv',
                 'joint_states.csv', 'head_pose.csv', 'evaluation.json', 'plot.png',
                 'animation.mp4', 'animation.gif'):
        assert folder.has(name), name
    manifest = folder.read_manifest()
    counts = manifest.counts
    assert counts['vehicle'] == pytest.approx(100 * DRIVE_S, abs=2)  # every sample, 100 Hz
    assert counts['can_frames'] > 1000 and counts['joint_states'] > 50
    assert manifest.extra['driver_faults'] == []
    # The run's params.yaml is what its nodes ran with, demo overrides included.
    params = folder.read_parameters()
    assert params['driver.autostart'] is True
    assert params['can.channel'] == manifest.bus.channel


def test_measured_joints_follow_the_setpoints(demo_run):
    folder, _ = demo_run
    setpoint, joints = folder.read_table('setpoint'), folder.read_table('joint_states')
    inside = (joints.time_s > setpoint.time_s[0]) & (joints.time_s < setpoint.time_s[-1])
    for joint in ('yaw_rad', 'crank_rad'):
        wanted = np.interp(joints.time_s[inside], setpoint.time_s, setpoint[joint])
        error = joints[joint][inside] - wanted
        assert np.max(np.abs(error)) < np.radians(0.5), joint
    # The pull-away moves the chair (tilt back), so "follow" is not "both stay at 0".
    assert np.ptp(setpoint['crank_rad']) > np.radians(0.2)
    assert np.ptp(joints['crank_rad']) > np.radians(0.2)
    scores = json.loads(folder.file('evaluation.json').read_text())
    assert scores['tracking']['crank']['rms_deg'] < 0.5
    assert scores['cueing']['manoeuvre'] == 'run'


def test_the_animation_has_the_frames_the_manifest_counts(demo_run):
    folder, _ = demo_run
    counts = folder.read_manifest().counts
    with imageio.get_reader(folder.file('animation.mp4')) as reader:
        frames = sum(1 for _ in reader)
    assert frames == counts['animation_frames'] > 10
    assert len(imageio.mimread(folder.file('animation.gif'))) == counts['gif_frames']


def test_replaying_the_demo_log_reproduces_its_joint_states(demo_run, ros_env):
    folder, _ = demo_run
    result = _spheroplat(['replay', str(folder.path), '--check', '--interface', 'virtual',
                          '--channel', 'demo-replay', '--start', str(DRIVE_S - 1.5),
                          '--duration', '1.0'], ros_env)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'replay reproduces the recorded joint states' in result.stdout


@pytest.mark.parametrize('speed', ['0', '-2', 'nan', 'fast'])
def test_a_replay_speed_that_is_not_above_zero_is_refused_before_playing(speed, ros_env,
                                                                         tmp_path):
    result = _spheroplat(['replay', str(tmp_path), '--speed', speed], ros_env)
    assert result.returncode == 2
    assert '--speed: must be a finite number above 0' in result.stderr
    assert 'replaying' not in result.stdout


def test_the_recorded_joint_states_hold_every_published_cycle_of_the_log(demo_run):
    # One process runs every node of the demo, and its executor falls behind the 250 Hz
    # topics; the state node publishes every 5th cycle there (demo.cycles_per_publish),
    # and the recorder gets every one it published.
    folder, _ = demo_run
    params = folder.read_parameters()
    every = int(params['state.cycles_per_publish'])
    assert every == int(params['demo.cycles_per_publish']) > 1
    start = folder.read_manifest().start_time_unix_s
    scaling = {j: JointScaling.from_parameters(params, j) for j in ('yaw', 'crank')}
    tracker = PlatformStateTracker.from_parameters(params)
    log_cycles = []  # (time since start s, yaw counts, crank counts), every cycle
    for message in read_can_log(folder.can_log):
        tracker.feed_message(message)
        log_cycles += [(message.timestamp - start, scaling['yaw'].to_counts(c.positions[0]),
                        scaling['crank'].to_counts(c.positions[1]))
                       for c in tracker.take_cycles()]
    joints = folder.read_table('joint_states')
    recorded = {(scaling['yaw'].to_counts(y), scaling['crank'].to_counts(c))
                for y, c in zip(joints['yaw_rad'], joints['crank_rad'], strict=True)}
    # From just after the first recorded row to just before the log's end (the state
    # node's last cycles may close after the log is cut).
    first, last = joints.time_s[0] + 0.5, log_cycles[-1][0] - 0.1
    published = [(y, c) for k, (t, y, c) in enumerate(log_cycles)
                 if first < t < last and k % every == 0]
    assert len(published) > 0.8 * (last - first) / float(params['can.cycle_period']) / every
    missing = [pair for pair in published if pair not in recorded]
    assert not missing, f'{len(missing)} of {len(published)} published cycles not recorded'
    inside = (joints.time_s > first) & (joints.time_s < last)
    assert inside.sum() == pytest.approx(len(published), abs=2)  # and no other cycle

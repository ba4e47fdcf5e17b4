"""`spheroplat demo` end to end, shortened, beside a busy loop: the chain as processes
(sim_drive, state, driver, cueing, the recorder) leaves a run folder whose measured joints
follow the setpoints, with a plot, scores and an animation, and whose CAN log replayed to
a state node reproduces the recorded joint states. The busy loop is there because a
user's machine is rarely idle: the chain must hold its cycle beside it, with the
platform's own supervision (no fault, no recovery)."""

import itertools
import json
import os
import re
import socket
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

from spheroplat_ros.chain import CHAIN
from spheroplat_ros.cli import demo
from spheroplat_ros.core.can.can_log import read_can_log
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.realtime import data_path_priority
from spheroplat_ros.core.runs.run_folder import RunFolder
from spheroplat_ros.core.state.platform_state import PlatformStateTracker

from conftest import PLATFORM_YAML, REPO_ROOT, fresh_domain_env

DRIVE_S = 4.0
COMMAND_TIMEOUT_S = 300  # a guard against a hang, not a timing check


def _spheroplat(args, env) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'spheroplat_ros.cli.main', *args],
        env=env,
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=COMMAND_TIMEOUT_S,
        check=False,
    )


@pytest.fixture(scope='module')
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo') / 'run'
    hog = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
    try:
        result = _spheroplat(
            ['demo', '--duration', str(DRIVE_S), '--out', str(out), '--fps', '4'],
            fresh_domain_env(),
        )
    finally:
        hog.kill()
        hog.wait()
    assert result.returncode == 0, result.stdout + result.stderr
    return RunFolder(out, create=False), result


def test_the_bus_port_is_free_and_below_every_dds_port():
    # DDS's default port mapping: 7400 + 250 x domain + offset. A demo bus on such a port
    # heard a participant's discovery announcements as CAN frames (cli/demo.UDP_PORTS).
    ports = {demo.free_udp_port() for _ in range(20)}
    assert all(1024 < port < 7400 for port in ports), ports
    assert len(ports) > 1  # picked at random: two runs side by side rarely try the same
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(('', demo.UDP_PORTS.start))
        assert demo.UDP_PORTS.start not in {demo.free_udp_port() for _ in range(200)}


def test_the_demo_says_which_bus_and_where_the_run_folder_is(demo_run):
    folder, result = demo_run
    assert result.stdout.startswith('CAN bus: ')
    kind = folder.read_manifest().bus.kind
    expected = {'udp': 'python-can udp_multicast', 'vcan0': 'SocketCAN vcan0'}[kind]
    assert expected in result.stdout.splitlines()[0]
    assert f'run folder: {folder.path}' in result.stdout
    assert 'demo [' in result.stderr  # the progress line


def test_the_run_folder_has_everything(demo_run):
    folder, _ = demo_run
    for name in (
        'run.json',
        'params.yaml',
        'can.log',
        'vehicle.csv',
        'setpoint.csv',
        'joint_states.csv',
        'head_pose.csv',
        'recording.mcap',
        'evaluation.json',
        'plot.png',
        'animation.mp4',
        'animation.gif',
    ):
        assert folder.has(name), name
    manifest = folder.read_manifest()
    counts = manifest.counts
    assert counts['vehicle'] == pytest.approx(100 * DRIVE_S, abs=2)  # every sample, 100 Hz
    assert counts['can_frames'] > 1000 and counts['joint_states'] > 50
    assert manifest.extra['driver_faults'] == []
    assert manifest.extra['driver_recoveries'] == []
    # The run's params.yaml is what its nodes ran with: the platform's own cycle and
    # supervision, only the bus and the driver's autostart the demo's.
    params = folder.read_parameters()
    shipped = load_parameters(PLATFORM_YAML)
    assert set(manifest.extra['demo_overrides']) <= {
        'can.interface',
        'can.channel',
        'driver.use_bcm_sync',
        'driver.autostart',
    }
    for name in (
        'can.cycle_period',
        'can.tpdo_missing_cycles',
        'can.master_heartbeat_period',
        'can.drive_heartbeat_period',
        'driver.setpoint_timeout',
        'drives.yaw.following_error_window',
        'drives.crank.following_error_window',
    ):
        assert params[name] == shipped[name], name
    assert params['driver.autostart'] is True
    assert params['can.channel'] == manifest.bus.channel


def test_every_process_logged_into_the_run_folder_and_ended_cleanly(demo_run):
    folder, _ = demo_run
    processes = folder.read_manifest().extra['processes']
    assert set(processes['returncodes']) == {'recorder', *(n.name for n in CHAIN)}
    assert all(code == 0 for code in processes['returncodes'].values()), processes
    for name in processes['returncodes']:
        log = folder.file(f'logs/{name}.log').read_text()
        assert log.startswith('$ ') and 'Traceback' not in log, (name, log[-2000:])
    # Each real-time thread said what scheduling it got (real-time here: the tests run
    # as root; elsewhere the same line says why not): the cycle threads at rt.priority,
    # the data path one below.
    cycle = int(folder.read_parameters()['rt.priority'])
    for name, thread, priority in (
        ('driver', 'drive-cycle', cycle),
        ('driver', 'drive-receive', cycle),
        ('sim_drive', 'sim_drives', cycle),
        ('state', 'state-receive', data_path_priority(cycle)),
        ('cueing', 'cueing-output', data_path_priority(cycle)),
    ):
        assert re.search(
            rf'{thread}: (SCHED_FIFO priority {priority},|normal scheduling \()',
            folder.file(f'logs/{name}.log').read_text(),
        ), (name, thread)
    # The driver and the drives, the two ends of one SYNC-TPDO1 loop, share one CPU once
    # real-time (core/realtime.pin_process_to_cpu): the same one, rt.cpu -1 the last.
    for name in ('driver', 'sim_drive'):
        log = folder.file(f'logs/{name}.log').read_text()
        pinned = re.search(r'CPU affinity: \d+ threads pinned to CPU (\d+) \(rt\.cpu -1\)', log)
        if re.search(r'MainThread: SCHED_FIFO priority', log):
            assert pinned and int(pinned.group(1)) == max(os.sched_getaffinity(0)), name
        else:
            assert 'CPU affinity: not pinned (normal scheduling)' in log, name


def test_measured_joints_follow_the_setpoints(demo_run):
    folder, _ = demo_run
    setpoint, joints = folder.read_table('setpoint'), folder.read_table('joint_states')
    inside = (joints.time_s > setpoint.time_s[0] + 0.2) & (joints.time_s < setpoint.time_s[-1])
    # The drives follow a setpoint a few cycles after the cueing published it, more when
    # the one-process demo's interpreter is busy: follow = the same trajectory, shifted by
    # a lag found here (at most 0.2 s), within 0.5°.
    lags = np.arange(0.0, 0.2, 0.002)  # s
    for joint in ('yaw_rad', 'crank_rad'):
        worst = [
            np.max(
                np.abs(
                    joints[joint][inside]
                    - np.interp(joints.time_s[inside] - lag, setpoint.time_s, setpoint[joint])
                )
            )
            for lag in lags
        ]
        assert min(worst) < np.radians(0.5), (joint, np.degrees(worst[0]), min(worst))
    # The pull-away moves the chair (tilt back), so "follow" is not "both stay at 0".
    assert np.ptp(setpoint['crank_rad']) > np.radians(0.2)
    assert np.ptp(joints['crank_rad']) > np.radians(0.2)
    scores = json.loads(folder.file('evaluation.json').read_text())
    assert scores['tracking']['crank']['rms_deg'] < 0.5
    assert scores['cueing']['manoeuvre'] == 'run'


def test_the_measured_motion_cues_as_the_simulated_cueing_did(demo_run):
    # evaluation.json scores the cueing twice: simulated over the input, and on the
    # joints the drives reported. The platform renders what the cueing computed, a few
    # cycles later (the chain's delay: cueing, bus, drives). The forward force is held
    # close (4 s demos here: r 0.943 to 0.944 against 0.946). The pitch rate, a small
    # signal, follows the one process's stalls: 0.528 to 0.538 here against 0.536, but
    # 0.425 once on a loaded CI host; it must keep most of its correlation.
    folder, result = demo_run
    scores = json.loads(folder.file('evaluation.json').read_text())
    simulated, measured = scores['cueing']['channels'], scores['measured_cueing']['channels']
    assert re.search(
        r'^cueing \w+: perceived correlation -?[0-9.]+, false cues \d+; '
        r'measured -?[0-9.]+, false cues \d+, [+-][0-9.]+ s behind$',
        result.stdout,
        re.MULTILINE,
    ), result.stdout
    force, force_measured = simulated['specific_force_x'], measured['specific_force_x']
    assert force_measured['correlation'] == pytest.approx(force['correlation'], abs=0.05)
    assert -0.02 <= force_measured['delay_s'] - force['delay_s'] <= 0.25
    others = [
        name
        for name in scores['cueing']['rendered_channels']
        if name != 'specific_force_x' and simulated[name]['correlation'] is not None
    ]
    assert others  # the pitch rate of the tilt coordination, at least
    for name in others:
        assert measured[name]['correlation'] > 0.6 * simulated[name]['correlation'] > 0, name


def test_the_animation_has_the_frames_the_manifest_counts(demo_run):
    folder, _ = demo_run
    counts = folder.read_manifest().counts
    with imageio.get_reader(folder.file('animation.mp4')) as reader:
        frames = sum(1 for _ in reader)
    assert frames == counts['animation_frames'] > 10
    assert len(imageio.mimread(folder.file('animation.gif'))) == counts['gif_frames']


def test_replaying_the_demo_log_reproduces_its_joint_states(demo_run, ros_env):
    folder, _ = demo_run
    # The last 1.5 s of the drive, which starts once the platform is up (the vehicle's
    # first sample; times are from the run's start).
    drive_start_s = float(folder.read_table('vehicle')['time_s'][0])
    result = _spheroplat(
        [
            'replay',
            str(folder.path),
            '--check',
            '--interface',
            'virtual',
            '--channel',
            'demo-replay',
            '--start',
            str(drive_start_s + DRIVE_S - 1.5),
            '--duration',
            '1.0',
        ],
        ros_env,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'replay reproduces the recorded joint states' in result.stdout


@pytest.mark.parametrize('speed', ['0', '-2', 'nan', 'fast'])
def test_a_replay_speed_that_is_not_above_zero_is_refused_before_playing(speed, ros_env, tmp_path):
    result = _spheroplat(['replay', str(tmp_path), '--speed', speed], ros_env)
    assert result.returncode == 2
    assert '--speed: must be a finite number above 0' in result.stderr
    assert 'replaying' not in result.stdout


def test_the_recorder_holds_every_message_published_on_its_topics(demo_run):
    manifest = demo_run[0].read_manifest()
    published = manifest.extra['published']
    assert set(published) == {'vehicle', 'setpoint', 'joint_states', 'head_pose'}
    # Vehicle samples and cycles as their publishers counted them; setpoints as the span
    # of the cueing's 4 ms stamp grid (a setpoint lost leaves a hole in it).
    assert {topic: manifest.counts[topic] for topic in published} == published
    assert published['setpoint'] > 250 * DRIVE_S  # the cueing's 250 Hz, start-up included
    stamps = demo_run[0].read_table('setpoint')['time_s']
    assert np.allclose(np.diff(stamps), 0.004, atol=1e-6)
    assert manifest.extra['setpoints']['rate_hz'] == pytest.approx(250.0, rel=1e-4)


def test_the_recorded_joint_states_hold_every_published_cycle_of_the_log(demo_run):
    # The state node publishes every cycle it closes (state.cycles_per_publish 1), and the
    # recorder, started before it and matched before the driver starts the cycles,
    # keeps each of them.
    folder, _ = demo_run
    params = folder.read_parameters()
    assert int(params['state.cycles_per_publish']) == 1
    state = folder.read_manifest().extra['state_node']
    joints = folder.read_table('joint_states')
    # Nothing lost between the node and the recorder, nor in the node's backlog.
    assert state['cycles dropped (backlog full)'] == 0
    assert len(joints['yaw_rad']) == state['cycles published'] == state['cycles'] > 500
    scaling = {j: JointScaling.from_parameters(params, j) for j in ('yaw', 'crank')}
    tracker = PlatformStateTracker.from_parameters(params)
    index: dict[tuple[int, int], list[int]] = {}  # (yaw, crank) counts -> cycles of the log
    for message in read_can_log(folder.can_log):
        tracker.feed_message(message)
        for cycle in tracker.take_cycles():
            pair = (
                scaling['yaw'].to_counts(cycle.positions[0]),
                scaling['crank'].to_counts(cycle.positions[1]),
            )
            index.setdefault(pair, []).append(tracker.cycles_closed - 1)
    rows = [
        (scaling['yaw'].to_counts(y), scaling['crank'].to_counts(c))
        for y, c in zip(joints['yaw_rad'], joints['crank_rad'], strict=True)
    ]
    # Every recorded row is a cycle of the log (rows after the log was cut aside), and the
    # node closed as many cycles as the log holds (a few more: the log was cut first).
    logged = [pair in index for pair in rows]
    assert sum(logged) >= len(rows) - 100 and all(logged[: len(rows) // 2])
    # The node's socket and the recorder's are two readers of one udp_multicast bus: beside
    # the busy loop, the state node's socket once dropped 34 of 1846 cycles while its
    # process stalled (the recorder's log held them). Not a loss between the node and the
    # recorder (asserted exactly above), a loss on the node's own socket: at most 2 %.
    assert 0.98 * tracker.cycles_closed - 2 <= state['cycles'] <= tracker.cycles_closed + 100
    # While the platform moves, a pair names one cycle of the log: consecutive rows are
    # consecutive cycles. (The node and the log's reader may see two threads' frames in
    # another order: a cycle closed one frame apart shifts the count by one.)
    cycle_of = [index[p][0] if p in index and len(index[p]) == 1 else None for p in rows]
    gaps = [b - a for a, b in itertools.pairwise(cycle_of) if a is not None and b is not None]
    assert len(gaps) > 250, len(gaps)
    assert all(gap >= 0 for gap in gaps), sorted(set(gaps))  # in order, none twice
    # Cycles the node's own socket lost (see above) show as longer steps: at most 2 %.
    assert sum(gap - 1 for gap in gaps if gap > 2) <= 0.02 * len(rows), sorted(set(gaps))
    assert gaps.count(1) >= 0.99 * len(gaps), sorted(set(gaps))


def test_the_one_process_demo_on_the_virtual_bus_still_runs(tmp_path):
    # --bus virtual: every node in the demo's process, for when no bus crosses processes.
    result = _spheroplat(
        [
            'demo',
            '--bus',
            'virtual',
            '--duration',
            '2',
            '--out',
            str(tmp_path / 'run'),
            '--no-animation',
        ],
        fresh_domain_env(),
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'python-can virtual bus' in result.stdout.splitlines()[0]
    manifest = RunFolder(tmp_path / 'run', create=False).read_manifest()
    assert manifest.counts['joint_states'] > 50 and manifest.counts['setpoint'] > 500


def test_the_mcap_recording_holds_every_topic_and_the_csvs_rows(demo_run):
    # Opened by readers that are not ours: Foxglove's mcap_ros2 decoder and rosbags (with
    # no types of its own: it decodes from the definitions in the file).
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    folder, _ = demo_run
    path = folder.file('recording.mcap')
    with path.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        decoded: dict[str, list] = {}
        for _, channel, _, message in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append(message)
    published = {
        '/vehicle/imu',
        '/platform/setpoint',
        '/joint_states',
        '/platform/head_pose',
        '/platform/head_deviation',
        '/platform/markers',
        '/diagnostics',
        '/rosout',
    }
    assert set(decoded) == published, sorted(decoded)  # the demo publishes no accel, odom
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as bag:
        assert {c.topic for c in bag.connections} == published | {
            '/vehicle/accel',
            '/vehicle/odom',
        }
        counts: dict[str, int] = {}
        for connection, _, raw in bag.messages():
            bag.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts == {topic: len(messages) for topic, messages in decoded.items()}
    # Every node of the chain and the recorder report on /diagnostics, named
    # '<node>: <what>'; the chain's nodes log to /rosout.
    statuses = {s.name.split(':')[0] for m in decoded['/diagnostics'] for s in m.status}
    assert {'sim_drive', 'state', 'driver', 'cueing', 'recorder'} <= statuses, statuses
    assert {'sim_drive', 'state', 'driver', 'cueing'} <= {m.name for m in decoded['/rosout']}
    assert len(decoded['/platform/head_deviation']) == len(decoded['/platform/head_pose'])

    # The same messages as the CSVs' rows: times from the stamps, values to 12 digits.
    start = folder.read_manifest().start_time_unix_s

    def rows(topic, values):
        return np.array(
            [
                [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - start, *values(m)]
                for m in decoded[topic]
            ]
        )

    def joints(message, names):
        index = {name: i for i, name in enumerate(message.name)}
        return [message.position[index[n]] for n in names] + [
            message.velocity[index[n]] for n in names
        ]

    expected = {
        'vehicle': rows(
            '/vehicle/imu',
            lambda m: [
                m.linear_acceleration.x,
                m.linear_acceleration.y,
                m.linear_acceleration.z,
                m.angular_velocity.x,
                m.angular_velocity.y,
                m.angular_velocity.z,
            ],
        ),
        'setpoint': rows('/platform/setpoint', lambda m: joints(m, ['yaw', 'crank'])),
        'joint_states': rows(
            '/joint_states', lambda m: joints(m, ['yaw', 'crank', 'coupler', 'output_crank'])
        ),
        'head_pose': rows(
            '/platform/head_pose',
            lambda m: [
                m.pose.position.x,
                m.pose.position.y,
                m.pose.position.z,
                m.pose.orientation.x,
                m.pose.orientation.y,
                m.pose.orientation.z,
                m.pose.orientation.w,
            ],
        ),
    }
    for table, values in expected.items():
        csv = folder.read_table(table).data
        columns = values.shape[1]
        assert csv.shape[0] == values.shape[0] > 10, table
        np.testing.assert_allclose(csv[:, :columns], values, rtol=1e-10, atol=1e-9, err_msg=table)
    deviation = [m.data for m in decoded['/platform/head_deviation']]
    np.testing.assert_allclose(
        folder.read_table('head_pose')['deviation_m'], deviation, rtol=1e-6, atol=1e-9
    )

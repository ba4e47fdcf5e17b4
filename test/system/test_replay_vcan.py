"""Record on vcan0, replay with can-utils' canplayer on vcan0 to the state node running
as its own process: it publishes the recorded joint states again, to the encoders'
resolution; and again with the real foreign CANopen traffic of
extdata/canopen/hilch_traces (NMT, heartbeats of nodes 1 and 2, SDO, PDOs, EMCY; see its
SOURCES.md) mixed in, which the state node must ignore.

Runs where vcan0 exists:
``tools/vcan_vm.sh .venv/bin/python -m pytest -m vcan test/system/test_replay_vcan.py``.
"""

import shutil
import signal
import subprocess
import sys
import time

import can
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from replay_harness import HILCH, KIN, PARAMS, record_state_run

from spheroplat_ros.core.can_log import (
    canplayer_command,
    log_channels,
    mix_foreign_traffic,
    read_can_log,
    time_scaled,
    write_can_log,
)
from spheroplat_ros.core.replay_check import (
    cycle_tolerances,
    encoder_tolerances,
    joint_state_agreement,
)
from spheroplat_ros.core.run_folder import RunFolder
from spheroplat_ros.nodes.recorder_node import RecorderNode

from conftest import REPO_ROOT

pytestmark = pytest.mark.vcan
DEADLINE = 180.0  # s: a guard against a hang (the VM may emulate the CPU), not a timing
# The log is played at a tenth of its pace (a cycle every 40 ms) to a state node that
# publishes every 4 ms, so that even an emulated CPU publishes (nearly) every cycle.
REPLAY_SPEED = 0.1


def _vcan0() -> can.BusABC:
    return can.Bus(interface='socketcan', channel='vcan0')


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """A short run recorded on vcan0: the recorder's can.log and the state node's states."""
    return record_state_run(tmp_path_factory.mktemp('vcan_run') / 'run', _vcan0,
                            duration_s=0.6)


class StateProcess:
    """The state node as a process on vcan0, and a recorder of what it publishes."""

    def __init__(self, run: RunFolder, out, env) -> None:
        command = [sys.executable, '-m', 'spheroplat_ros.nodes.state_node', '--ros-args',
                   '--params-file', str(run.file('params.yaml')),
                   '-p', 'can.interface:=socketcan', '-p', 'can.channel:=vcan0',
                   '-p', 'state.publish_rate:=250.0']
        self.proc = subprocess.Popen(command, env=env, cwd=REPO_ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(env['ROS_DOMAIN_ID']))
        self.folder = RunFolder(out)
        self.listener = RecorderNode(self.folder, time.time(),
                                     KIN.neutral_head_position().tolist(), context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.listener)

    def spin_until(self, condition, what: str) -> None:
        end = time.monotonic() + DEADLINE
        while not condition():
            assert self.proc.poll() is None, f'state node exited:\n{self.proc.stdout.read()}'
            assert time.monotonic() < end, what
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() > end, 'spin_for')

    def close(self) -> str:
        self.listener.close()
        self.executor.shutdown()
        self.listener.destroy_node()
        rclpy.try_shutdown(context=self.context)
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            output, _ = self.proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            output, _ = self.proc.communicate()
        return output


def _replay_with_canplayer(recorded: RunFolder, messages, tmp_path, env) -> RunFolder:
    log = tmp_path / 'replay.log'
    write_can_log(log, time_scaled(messages, REPLAY_SPEED))
    state = StateProcess(recorded, tmp_path / 'replayed', env)
    try:
        # Published before our reader is matched, the first states would reach no one.
        state.spin_until(lambda: state.listener.count_publishers('joint_states') > 0,
                         'the state node never appeared on DDS')
        state.spin_for(2.0)
        player = subprocess.Popen(canplayer_command(log, 'vcan0', log_channels(messages)),
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        state.spin_until(lambda: player.poll() is not None, 'canplayer did not finish')
        assert player.returncode == 0, player.stdout.read()
        state.spin_for(2.0)
    finally:
        output = state.close()
    assert state.proc.returncode == 0, output
    assert 'Traceback' not in output, output
    return state.folder


def _assert_reproduced(recorded: RunFolder, replayed: RunFolder) -> None:
    agreement = joint_state_agreement(recorded.read_table('joint_states'),
                                      replayed.read_table('joint_states'),
                                      encoder_tolerances(PARAMS), cycle_tolerances(PARAMS))
    report = '\n'.join(a.describe() for a in agreement.values())
    assert all(a.ok() for a in agreement.values()), report
    assert agreement['crank_rad'].rows >= 10, report


def test_canplayer_replay_reproduces_the_recorded_joint_states(recorded, ros_env, tmp_path):
    assert shutil.which('canplayer'), 'can-utils is missing (tools/vcan_vm.sh installs it)'
    messages = read_can_log(recorded.can_log)
    assert log_channels(messages) == ['vcan0']
    replayed = _replay_with_canplayer(recorded, messages, tmp_path, ros_env)
    _assert_reproduced(recorded, replayed)


def test_with_foreign_canopen_traffic_mixed_in(recorded, ros_env, tmp_path):
    messages = read_can_log(recorded.can_log)
    platform_frames = len(messages)
    for trace in sorted(HILCH.glob('*.log')):
        # Packed 50x: hundreds of frames of each installation inside the short run.
        messages = mix_foreign_traffic(messages, read_can_log(trace), speedup=50.0)
    assert len(messages) - platform_frames > 1000
    ids = {m.arbitration_id for m in messages}
    assert {0x000, 0x701, 0x702, 0x602} <= ids  # NMT, our nodes' ids in heartbeat and SDO
    replayed = _replay_with_canplayer(recorded, messages, tmp_path, ros_env)
    _assert_reproduced(recorded, replayed)

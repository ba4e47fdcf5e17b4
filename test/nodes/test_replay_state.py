"""Record -> replay on a virtual bus: the state node fed the replayed can.log publishes
the recorded joint states again, to the encoders' resolution, with and without the real
foreign CANopen traffic of extdata/canopen/hilch_traces mixed in."""

import itertools
import threading
import time

import can
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from replay_harness import HILCH, KIN, PARAMS, record_state_run, state_overrides

from spheroplat_ros.core.can_log import mix_foreign_traffic, read_can_log, replay
from spheroplat_ros.core.replay_check import (
    cycle_tolerances,
    encoder_tolerances,
    joint_state_agreement,
)
from spheroplat_ros.core.run_folder import RunFolder
from spheroplat_ros.nodes.recorder_node import RecorderNode
from spheroplat_ros.nodes.state_node import StateNode

_channels = itertools.count()
DEADLINE = 30.0  # s: a safety net against a hang, not a timing check
# Played at a fifth of its pace (a cycle every 20 ms) to a state node ticking every 4 ms,
# the replay publishes every cycle's positions, so it holds every recorded one.
REPLAY_SPEED = 0.2
PUBLISH_RATE_HZ = 250.0


def _virtual():
    channel = f'replay-state-{next(_channels)}'
    return lambda: can.Bus(interface='virtual', channel=channel)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    return record_state_run(tmp_path_factory.mktemp('recorded') / 'run', _virtual(),
                            duration_s=0.6)


def _replay_into_state_node(messages, out) -> RunFolder:
    """Play ``messages`` slowly to a state node that publishes faster than they come."""
    context = Context()
    rclpy.init(context=context)
    open_bus = _virtual()
    node_bus, player = open_bus(), open_bus()
    folder = RunFolder(out)
    state = StateNode(bus=node_bus, context=context,
                      parameter_overrides=state_overrides(PUBLISH_RATE_HZ))
    listener = RecorderNode(folder, time.time(), KIN.neutral_head_position().tolist(),
                            context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(state)
    executor.add_node(listener)
    thread = threading.Thread(target=replay, args=(messages, player),
                              kwargs={'speed': REPLAY_SPEED})
    try:
        # Frames played before the listener is matched would be published to no one.
        end = time.monotonic() + DEADLINE
        while (listener.count_publishers('joint_states') == 0
               or state.count_subscribers('joint_states') == 0):
            assert time.monotonic() < end, 'the listener never saw the state node'
            executor.spin_once(timeout_sec=0.01)
        settle = time.monotonic() + 0.5
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.01)
        thread.start()
        end = time.monotonic() + DEADLINE
        while thread.is_alive():
            assert time.monotonic() < end, 'the replay did not finish'
            executor.spin_once(timeout_sec=0.005)
        settle = time.monotonic() + 0.3
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.01)
    finally:
        thread.join()
        listener.close()
        executor.shutdown()
        state.destroy_node()
        listener.destroy_node()
        node_bus.shutdown()
        player.shutdown()
        rclpy.try_shutdown(context=context)
    return folder


def _assert_reproduced(recorded, replayed) -> None:
    agreement = joint_state_agreement(recorded.read_table('joint_states'),
                                      replayed.read_table('joint_states'),
                                      encoder_tolerances(PARAMS), cycle_tolerances(PARAMS))
    report = '\n'.join(a.describe() for a in agreement.values())
    assert all(a.ok() for a in agreement.values()), report
    assert agreement['crank_rad'].rows >= 20, report


def test_the_recorded_run_has_a_log_and_joint_states(recorded):
    counts = recorded.count_rows()
    assert counts['can_frames'] > 400
    assert counts['joint_states'] >= 20


def test_replay_reproduces_the_recorded_joint_states(recorded, tmp_path):
    replayed = _replay_into_state_node(read_can_log(recorded.can_log), tmp_path / 'replay')
    _assert_reproduced(recorded, replayed)


def test_replay_with_foreign_canopen_traffic_still_reproduces_them(recorded, tmp_path):
    messages = read_can_log(recorded.can_log)
    for trace in sorted(HILCH.glob('*.log')):
        # Packed 50x so that hundreds of each trace's frames land inside the short run.
        messages = mix_foreign_traffic(messages, read_can_log(trace), speedup=50.0)
    foreign = len(messages) - recorded.count_rows()['can_frames']
    assert foreign > 1000
    replayed = _replay_into_state_node(messages, tmp_path / 'replay')
    _assert_reproduced(recorded, replayed)

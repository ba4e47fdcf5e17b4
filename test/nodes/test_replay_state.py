"""Record -> replay on a virtual bus: the state node fed the replayed can.log publishes
the recorded joint states again, to the encoders' resolution, with and without the real
foreign CANopen traffic of extdata/canopen/hilch_traces mixed in."""

import itertools

import can
import pytest
from replay_harness import (
    HILCH,
    PARAMS,
    assert_replay_reproduces,
    assert_same_cycles,
    record_state_run,
)

from spheroplat_ros.core.can.can_log import mix_foreign_traffic, read_can_log
from spheroplat_ros.core.runs.run_folder import RunFolder
from spheroplat_ros.nodes.state_replay import replay_into_state_node

from conftest import REPO_ROOT, next_domain

_channels = itertools.count()
# Played at its own pace: the state node publishes every cycle, whatever its timing.
REPLAY_SPEED = 1.0


def _virtual():
    channel = f'replay-state-{next(_channels)}'
    return lambda: can.Bus(interface='virtual', channel=channel)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    return record_state_run(
        tmp_path_factory.mktemp('recorded') / 'run', _virtual(), duration_s=0.6
    )


def _replay_into_state_node(messages, out) -> RunFolder:
    folder, stats = replay_into_state_node(
        messages, _virtual(), out, PARAMS, speed=REPLAY_SPEED, domain_id=next_domain()
    )
    assert stats.frames == len(messages)
    return folder


def test_the_recorded_run_has_a_log_and_joint_states(recorded):
    counts = recorded.count_rows()
    assert counts['can_frames'] > 400
    assert counts['joint_states'] >= 20


def test_replay_reproduces_the_recorded_joint_states(recorded, tmp_path):
    messages = read_can_log(recorded.can_log)
    replayed = _replay_into_state_node(messages, tmp_path / 'replay')
    assert_replay_reproduces(recorded, replayed, messages)
    assert_same_cycles(recorded, replayed)


def test_replay_with_foreign_canopen_traffic_still_reproduces_them(recorded, tmp_path):
    messages = read_can_log(recorded.can_log)
    for trace in sorted(HILCH.glob('*.log')):
        # Packed 50x so that hundreds of each trace's frames land inside the short run.
        messages = mix_foreign_traffic(messages, read_can_log(trace), speedup=50.0)
    foreign = len(messages) - recorded.count_rows()['can_frames']
    assert foreign > 1000
    replayed = _replay_into_state_node(messages, tmp_path / 'replay')
    assert_replay_reproduces(recorded, replayed, messages)
    assert_same_cycles(recorded, replayed)


DEMO_SLICE = REPO_ROOT / 'test' / 'data' / 'demo_run_slice'


def test_a_demo_runs_can_log_replayed_gives_back_its_cycles(tmp_path):
    # A slice of a real `spheroplat demo` run (test/data/demo_run_slice): its state node
    # recorded every cycle, and the replay publishes the same cycles, bit for bit.
    demo = RunFolder(DEMO_SLICE, create=False)
    messages = read_can_log(demo.can_log)
    replayed = _replay_into_state_node(messages, tmp_path / 'replay')
    assert_replay_reproduces(demo, replayed, messages)
    assert_same_cycles(demo, replayed)
    assert len(demo.read_table('joint_states')) == 74

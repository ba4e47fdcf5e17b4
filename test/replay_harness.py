"""Record a short run of the state node on a CAN bus, for the replay tests.

The drives are stood in for by their traffic: every cycle (4 ms, as can.cycle_period)
a SYNC and both drives' TPDO1 (statusword, position actual) along a smooth motion,
heartbeats every 0.1 s. The state node and the recorder run in-process, each on a
socket of its own, so the run folder gets can.log from the bus and joint_states.csv
from what the state node published: a recorded run, as `spheroplat record` makes one.
"""

import math
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from spheroplat_ros.core.can.pdo import encode_tpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.runs.replay_check import (
    encoder_tolerances,
    joint_state_agreement,
    log_positions,
    positions_from_log,
)
from spheroplat_ros.core.runs.run_folder import RunFolder
from spheroplat_ros.core.state.platform_state import PlatformStateTracker
from spheroplat_ros.nodes.recorder_node import RecorderNode
from spheroplat_ros.nodes.state_node import StateNode
from spheroplat_ros.nodes.state_replay import drain_into_recorder

from conftest import private_context

#: Real CANopen traffic of other installations (extdata/canopen/hilch_traces/SOURCES.md).
HILCH = Path(__file__).resolve().parents[2] / 'shared' / 'extdata' / 'canopen' / 'hilch_traces'
PARAMS = load_parameters()
KIN = PlatformKinematics(LinkageGeometry.from_parameters(PARAMS))
SCALING = {j: JointScaling.from_parameters(PARAMS, j) for j in ('yaw', 'crank')}
NODE = {j: int(PARAMS[f'drives.{j}.node_id']) for j in ('yaw', 'crank')}
CYCLE_S = float(PARAMS['can.cycle_period'])
STATUS_ENABLED = 0x1637  # operation enabled, voltage enabled, remote, target reached


def motion(t: float) -> tuple[float, float]:
    """(yaw, crank) in rad at t s: swings inside the joints' ranges and speed limits."""
    crank_hi = KIN.crank_limits(0.5 * float(PARAMS['limits.tilt']))[1]
    crank_rate = 0.8 * float(PARAMS['limits.crank_velocity'])  # rad/s, peak
    yaw_rate = 0.8 * float(PARAMS['limits.yaw_velocity'])
    w_crank, w_yaw = crank_rate / crank_hi, 2.0 * math.pi * 0.7
    return (yaw_rate / w_yaw * math.sin(w_yaw * t), crank_hi * math.sin(w_crank * t))


def cycle_frames(t: float, cycle: int) -> list[can.Message]:
    """The frames of one cycle: SYNC, then each drive's TPDO1 (and heartbeats)."""
    frames = [can.Message(arbitration_id=0x080, data=b'', is_extended_id=False)]
    for joint, angle in zip(('yaw', 'crank'), motion(t), strict=True):
        counts = SCALING[joint].to_counts(angle)
        frames.append(
            can.Message(
                arbitration_id=0x180 + NODE[joint],
                is_extended_id=False,
                data=encode_tpdo1(STATUS_ENABLED, counts),
            )
        )
    if cycle % 25 == 0:
        frames += [
            can.Message(arbitration_id=0x700 + NODE[j], data=b'\x05', is_extended_id=False)
            for j in ('yaw', 'crank')
        ]
    return frames


def record_state_run(
    path,
    open_bus: Callable[[], can.BusABC],
    duration_s: float = 0.8,
    context: Context | None = None,
) -> RunFolder:
    """Drive the bus for ``duration_s`` at the cycle rate while state + recorder run."""
    own_context = context is None
    context = context or private_context()
    folder = RunFolder(path)
    folder.write_parameters(PARAMS)
    buses = [open_bus() for _ in range(3)]
    start = time.time()
    state = StateNode(bus=buses[0], context=context)
    recorder = RecorderNode(
        folder, start, KIN.neutral_head_position().tolist(), buses[1], context=context
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(state)
    executor.add_node(recorder)
    try:
        # What the state node publishes before the recorder is matched reaches no one.
        end = time.monotonic() + 120.0  # a guard against a hang, not a timing check
        while (
            recorder.count_publishers('joint_states') == 0
            or state.count_subscribers('joint_states') == 0
        ):
            assert time.monotonic() < end, 'the recorder never saw the state node'
            executor.spin_once(timeout_sec=0.01)
        settle = time.monotonic() + 0.5
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.01)
        began = time.monotonic()
        cycle = sent = 0
        while (t := cycle * CYCLE_S) <= duration_s:
            for frame in cycle_frames(t, cycle):
                buses[2].send(frame)
                sent += 1
            cycle += 1
            executor.spin_once(timeout_sec=0.0)  # at least once a cycle, even when late
            while time.monotonic() < began + cycle * CYCLE_S:
                executor.spin_once(timeout_sec=0.0005)
        # Every cycle the state node closed is published and recorded: on a slow (an
        # emulated) CPU the executor may still be well behind the bus.
        drain_into_recorder(executor, state, recorder, sent, limit_s=120.0)
        report = state.tracker_report()
        assert (
            report['cycles published'] == report['cycles'] == str(cycle)
            and recorder.rows['joint_states'] == cycle
        ), (report, recorder.rows)
    finally:
        recorder.close()
        executor.shutdown()
        state.destroy_node()
        recorder.destroy_node()
        for bus in buses:
            bus.shutdown()
        if own_context:
            rclpy.try_shutdown(context=context)
    return folder


def log_cycles(messages) -> int:
    """How many drive cycles a state node fed exactly ``messages`` closes."""
    tracker = PlatformStateTracker.from_parameters(PARAMS)
    for message in messages:
        tracker.feed_message(message)
    return tracker.cycles_closed


def assert_replay_reproduces(recorded: RunFolder, replayed: RunFolder, messages) -> None:
    """The replay published only the log's own positions, and the recorded ones again.

    Every position the replaying state node published is one a TPDO1 of ``messages``
    carried, to the count (no foreign frame taken for a TPDO1); every recorded position
    came back, to the count.
    """
    table = replayed.read_table('joint_states')
    exact = positions_from_log(table, log_positions(messages, PARAMS), encoder_tolerances(PARAMS))
    assert all(a.ok() for a in exact.values()), [a.describe() for a in exact.values()]
    agreement = joint_state_agreement(
        recorded.read_table('joint_states'), table, encoder_tolerances(PARAMS)
    )
    report = '\n'.join(a.describe() for a in agreement.values())
    assert all(a.ok() for a in agreement.values()), report
    assert agreement['crank_rad'].rows >= 10, report


def assert_same_cycles(recorded: RunFolder, replayed: RunFolder) -> None:
    """Recorded and replayed by this state node: the same cycles, in the same order.

    The state node publishes every drive cycle once, so a replay of a run it recorded
    gives back the same sequence of positions, bit for bit (the same counts, scaled the
    same way), not merely the same set.
    """
    for column in ('yaw_rad', 'crank_rad', 'coupler_rad', 'output_crank_rad'):
        want = recorded.read_table('joint_states')[column]
        got = replayed.read_table('joint_states')[column]
        assert want.size == got.size, f'{column}: {want.size} cycles recorded, {got.size} replayed'
        differ = np.flatnonzero(want != got)
        assert differ.size == 0, f'{column}: {differ.size} cycles differ, first at row {differ[0]}'

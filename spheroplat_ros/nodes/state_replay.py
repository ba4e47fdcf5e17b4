"""Replay a CAN log into a state node in this process and record what it publishes.

``spheroplat replay RUN --check`` and the replay tests use it to show that the state
node, fed a run's own ``can.log``, publishes the joint states that were recorded
(:mod:`spheroplat_ros.core.runs.replay_check` compares them). The state node and a recorder
(no CAN log) run on one executor in a private context; the log is played on a bus
socket of its own from a thread, at ``speed`` times its pace. The state node publishes
every drive cycle of the log, whatever the executor's timing.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from spheroplat_ros.core.can.can_log import ReplayStats, replay
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.runs.run_folder import RunFolder
from spheroplat_ros.nodes.recorder_node import RecorderNode
from spheroplat_ros.nodes.state_node import StateNode

#: s: a guard against a hang (a replay that never ends), not a timing requirement.
DEADLINE_S = 600.0


def replay_into_state_node(
    messages: Sequence[can.Message],
    open_bus: Callable[[], can.BusABC],
    out: str | Path,
    params: dict[str, Any],
    *,
    params_file: str | Path | None = None,
    speed: float = 1.0,
    on_frame: Callable[[int, can.Message], None] | None = None,
    domain_id: int | None = None,
) -> tuple[RunFolder, ReplayStats]:
    """Play ``messages`` to a state node; its joint states and head pose go to ``out``.

    ``open_bus()`` opens a socket on the bus to use (two are opened: the node's and the
    player's). ``params`` are the run's parameters (geometry for the recorder's head
    deviation); ``params_file`` is handed to the node as ``--params-file``. ``domain_id``
    (default: ``ROS_DOMAIN_ID``) keeps the replay's topics apart from other participants:
    the wait for the recorder to see the state node counts every ``joint_states``
    publisher and subscriber of the domain.
    """
    context = Context()
    args = ['spheroplat_replay', '--ros-args', '--log-level', 'warn']
    if params_file is not None:
        args += ['--params-file', str(params_file)]
    rclpy.init(context=context, args=args, domain_id=domain_id)
    node_bus, player = open_bus(), open_bus()
    folder = RunFolder(out)
    kinematics = PlatformKinematics(LinkageGeometry.from_parameters(params))
    # Every cycle, whatever the run's own state.cycles_per_publish: a superset of the
    # recorded joint states, not a subset in another phase.
    state = StateNode(
        bus=node_bus,
        context=context,
        parameter_overrides=[Parameter('state.cycles_per_publish', value=1)],
    )
    listener = RecorderNode(
        folder, time.time(), kinematics.neutral_head_position().tolist(), context=context
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(state)
    executor.add_node(listener)
    result: list[ReplayStats] = []
    thread = threading.Thread(
        target=lambda: result.append(replay(messages, player, speed=speed, on_frame=on_frame)),
        name='replay',
        daemon=True,
    )
    try:
        # Joint states published before the listener is matched would reach no one.
        end = time.monotonic() + DEADLINE_S
        while (
            listener.count_publishers('joint_states') == 0
            or state.count_subscribers('joint_states') == 0
        ):
            if time.monotonic() > end:
                raise TimeoutError('the recorder never saw the state node')
            executor.spin_once(timeout_sec=0.01)
        _spin_for(executor, 0.5)
        thread.start()
        while thread.is_alive():
            if time.monotonic() > end:
                raise TimeoutError('the replay did not end')
            executor.spin_once(timeout_sec=0.005)
        drain_into_recorder(executor, state, listener, len(messages))
    finally:
        thread.join(timeout=5.0)
        listener.close()
        executor.shutdown()
        state.destroy_node()
        listener.destroy_node()
        node_bus.shutdown()
        player.shutdown()
        rclpy.try_shutdown(context=context)
    if not result:
        raise RuntimeError('the replay thread failed')
    return folder, result[0]


def drain_into_recorder(
    executor: SingleThreadedExecutor,
    state: StateNode,
    listener: RecorderNode,
    frames: int,
    limit_s: float = 30.0,
) -> None:
    """Spin until the listener has every cycle the node made of the log (or ``limit_s``).

    The node must have taken all ``frames`` frames and published every cycle it closed:
    on a loaded machine the executor runs behind the log.
    """
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        report = state.tracker_report()
        if (
            int(report['frames']) >= frames
            and report['cycles published'] == report['cycles']
            and listener.rows['joint_states'] == int(report['cycles published'])
        ):
            return
        executor.spin_once(timeout_sec=0.01)


def _spin_for(executor: SingleThreadedExecutor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)

"""The state node as its own process on a real SocketCAN vcan0, read over DDS.

The test is the drives: it writes TPDO1s (and foreign traffic) on vcan0 with python-can
and reads joint_states and the head pose the node publishes. Runs where vcan0 exists:
``tools/vcan_vm.sh .venv/bin/python -m pytest -m vcan test/system/test_state_node_vcan.py``.
"""

import subprocess
import time

import can
import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from spheroplat_ros.chain import bus_parameters, node, node_command
from spheroplat_ros.core.can.pdo import encode_tpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics

from conftest import PLATFORM_YAML, REPO_ROOT, stop_process

pytestmark = pytest.mark.vcan
PARAMS = load_parameters(PLATFORM_YAML)
KIN = PlatformKinematics(LinkageGeometry.from_parameters(PARAMS))
SCALING = {j: JointScaling.from_parameters(PARAMS, j) for j in ('yaw', 'crank')}
NODE = {j: int(PARAMS[f'drives.{j}.node_id']) for j in ('yaw', 'crank')}
DEADLINE = 90.0  # s: a guard against a hang (the VM may emulate the CPU), not a timing


def test_state_node_on_vcan0_publishes_the_drives_positions(ros_env):
    yaw, crank = -0.7, 0.5 * KIN.crank_limits(PARAMS['limits.tilt'])[1]
    frames = [
        can.Message(
            arbitration_id=0x180 + NODE[j],
            is_extended_id=False,
            data=encode_tpdo1(0x1627, SCALING[j].to_counts(a)),
        )
        for j, a in (('yaw', yaw), ('crank', crank))
    ]
    foreign = [
        can.Message(arbitration_id=0x701, data=b'\x05', is_extended_id=False),  # heartbeat
        can.Message(arbitration_id=0x702, is_remote_frame=True, is_extended_id=False),
        can.Message(arbitration_id=0x18F, data=bytes(8), is_extended_id=False),
        can.Message(
            arbitration_id=0x605, data=bytes([0x40, 0, 0x10, 0, 0, 0, 0, 0]), is_extended_id=False
        ),
        can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False),  # refused
    ]
    command = node_command(node('state'), str(PLATFORM_YAML), bus_parameters('socketcan', 'vcan0'))
    proc = subprocess.Popen(
        command,
        env=ros_env,
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    bus = can.Bus(interface='socketcan', channel='vcan0')
    listener = rclpy.create_node('vcan_listener', context=context)
    joints: list[JointState] = []
    poses: list[PoseStamped] = []
    listener.create_subscription(JointState, 'joint_states', joints.append, 10)
    listener.create_subscription(PoseStamped, 'platform/head_pose', poses.append, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    try:
        end = time.monotonic() + DEADLINE
        while not (joints and poses):
            assert proc.poll() is None, f'state node exited:\n{proc.stdout.read()}'
            assert time.monotonic() < end, 'no joint_states over DDS from the state node'
            for frame in foreign + frames:
                bus.send(frame)
            executor.spin_once(timeout_sec=0.05)
        state = joints[-1]
        assert list(state.name) == ['yaw', 'crank', 'coupler', 'output_crank']
        assert abs(state.position[0] - yaw) <= SCALING['yaw'].resolution_rad
        assert abs(state.position[1] - crank) <= SCALING['crank'].resolution_rad
        coupler, output = KIN.passive_joints(crank)
        np.testing.assert_allclose(state.position[2:], [coupler, output], atol=1e-5)
        head = poses[-1].pose.position
        np.testing.assert_allclose(
            [head.x, head.y, head.z], KIN.head_position(yaw, crank), atol=1e-5
        )
        assert poses[-1].header.frame_id == 'base_link'
    finally:
        executor.shutdown()
        listener.destroy_node()
        rclpy.try_shutdown(context=context)
        bus.shutdown()
        output = stop_process(proc)
    assert proc.returncode == 0, output
    assert 'Traceback' not in output, output

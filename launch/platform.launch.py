"""The whole platform: cueing -> driver -> the drives on CAN -> state, and the robot model.

    ros2 launch spheroplat_ros platform.launch.py imu_topic:=/carla/ego/imu can_channel:=can0

Starts every node of :data:`spheroplat_ros.chain.CHAIN` but the simulated ones:
``state`` (joint_states, head pose, markers from the bus), ``driver`` (a lifecycle
node: the setpoints to the two CiA 402 drives over CAN) and ``cueing`` (simulator
accelerations -> joint setpoints), and ``robot_state_publisher`` with the URDF
generated from config/platform.yaml. Every node reads the same parameters file; the
nodes that take the bus get ``can_interface``, ``can_channel`` and ``use_bcm_sync``
over it.

A person sits on this machine: the driver is configured (bus open, drives checked) but
only activated, which enables the drives, with ``activate_driver:=true``; otherwise
the operator activates it deliberately: ``ros2 lifecycle set /driver activate``.
sim.launch.py includes this file with simulated drives and activates by default.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

from launch import LaunchDescription
from spheroplat_ros.chain import CHAIN, PACKAGE

#: Input topics of the cueing node that a simulator bridge usually publishes elsewhere:
#: launch argument -> (the cueing node's own topic name, default, description).
CUEING_INPUTS = {
    'imu_topic': (
        'vehicle/imu',
        'vehicle/imu',
        'sensor_msgs/Imu of the simulated vehicle or robot (remapped into cueing)',
    ),
}


def lifecycle_start(lifecycle_node):
    """Configure ``lifecycle_node`` at start; activate it once inactive if activate_driver."""
    activate = RegisterEventHandler(
        OnStateTransition(
            target_lifecycle_node=lifecycle_node,
            goal_state='inactive',
            entities=[
                EmitEvent(
                    event=ChangeState(
                        lifecycle_node_matcher=matches_action(lifecycle_node),
                        transition_id=Transition.TRANSITION_ACTIVATE,
                    )
                )
            ],
        ),
        condition=IfCondition(LaunchConfiguration('activate_driver')),
    )
    configure = EmitEvent(
        event=ChangeState(
            lifecycle_node_matcher=matches_action(lifecycle_node),
            transition_id=Transition.TRANSITION_CONFIGURE,
        )
    )
    return [activate, configure]  # the handler first, so that it sees the transition


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    with open(os.path.join(share, 'urdf', 'spheroplat.urdf'), encoding='utf-8') as urdf:
        robot_description = urdf.read()

    params_file = LaunchConfiguration('params_file')
    # The bus for every node that takes it, over what the parameters file says.
    can_overrides = {
        'can.interface': LaunchConfiguration('can_interface'),
        'can.channel': LaunchConfiguration('can_channel'),
        'driver.use_bcm_sync': LaunchConfiguration('use_bcm_sync'),
    }
    arguments = [
        DeclareLaunchArgument(
            'params_file',
            default_value=os.path.join(share, 'config', 'platform.yaml'),
            description='ROS 2 parameters file for every node',
        ),
        DeclareLaunchArgument(
            'can_interface',
            default_value='socketcan',
            description='python-can interface of the drives bus',
        ),
        DeclareLaunchArgument(
            'can_channel',
            default_value='vcan0',
            description='CAN channel: vcan0 (simulated), can0 (hardware)',
        ),
        DeclareLaunchArgument(
            'use_bcm_sync',
            default_value='true',
            choices=['true', 'false'],
            description="SYNC from the kernel's broadcast manager; false on "
            'any interface but socketcan, e.g. udp_multicast',
        ),
        DeclareLaunchArgument(
            'activate_driver',
            default_value='false',
            choices=['true', 'false'],
            description='true: enable the drives as soon as configured',
        ),
    ] + [
        DeclareLaunchArgument(arg, default_value=default, description=text)
        for arg, (_, default, text) in CUEING_INPUTS.items()
    ]

    nodes = []
    for entry in CHAIN:
        if entry.simulated:
            continue  # sim.launch.py's, never on a robot
        options = {
            'package': PACKAGE,
            'executable': entry.executable,
            'name': entry.name,
            'output': 'screen',
            'parameters': [params_file, can_overrides] if entry.takes_bus else [params_file],
        }
        if entry.name == 'cueing':
            options['remappings'] = [
                (topic, LaunchConfiguration(arg)) for arg, (topic, _, _) in CUEING_INPUTS.items()
            ]
        if entry.lifecycle:
            chain_node = LifecycleNode(namespace='', **options)
            nodes += [chain_node, *lifecycle_start(chain_node)]
        else:
            nodes.append(Node(**options))

    robot_state_publisher = Node(
        package='robot_state_publisher',
        executable='robot_state_publisher',
        name='robot_state_publisher',
        output='screen',
        parameters=[{'robot_description': robot_description}],
    )
    return LaunchDescription([*arguments, *nodes, robot_state_publisher])

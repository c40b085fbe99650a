"""The launch description of the whole stack, shared by the robots' launch files.

Only imported by ``ros2 launch`` (launch / launch_ros come with a full ROS 2 install;
they are not on PyPI).  Arguments: ``controller``, ``mode``
(realtime | lockstep), ``backend`` (sim | hardware), ``can_interface``,
``can_channel``, ``params_file`` (a ros__parameters YAML for all nodes).

launch_ros writes the arguments' values under ``/**``, after ``params_file``: an entry of
``params_file`` that names a node (``/fivebar/controller:``) wins over them for the keys
it sets, so the robots' YAML sets none of them (no ``controller`` there: the argument,
default computed_torque, decides; test/test_parameters_process.py).
"""
from __future__ import annotations


def stack_launch_description(robot: str, package: str, backend: str, params_file: str):
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    args = [
        DeclareLaunchArgument("controller", default_value="computed_torque", description="pose-space law"),
        DeclareLaunchArgument("mode", default_value="realtime", description="realtime or lockstep"),
        DeclareLaunchArgument("backend", default_value=backend, description="sim or hardware"),
        DeclareLaunchArgument("can_interface", default_value="socketcan", description="python-can interface"),
        DeclareLaunchArgument("can_channel", default_value="can0", description="CAN channel"),
        DeclareLaunchArgument("params_file", default_value=params_file, description="node parameters YAML"),
    ]
    common = [LaunchConfiguration("params_file"), {"robot": robot, "mode": LaunchConfiguration("mode")}]
    nodes = [
        Node(package=package, executable="controller", namespace=robot, output="screen",
             parameters=common + [{"controller": LaunchConfiguration("controller")}]),
        Node(package=package, executable="forward_kinematics", namespace=robot, output="screen",
             parameters=common),
        Node(package=package, executable="trajectory", namespace=robot, output="screen", parameters=common),
        Node(package=package, executable="bridge", namespace=robot, output="screen",
             # the realtime auto-enable waits for the two readers of joint_states started here
             parameters=common + [{"backend": LaunchConfiguration("backend"), "auto_enable_readers": 2,
                                   "can.interface": LaunchConfiguration("can_interface"),
                                   "can.channel": LaunchConfiguration("can_channel")}]),
    ]
    return LaunchDescription(args + nodes)


def view_launch_description(robot: str, package: str):
    """robot_state_publisher with ``package``'s urdf/<robot>.urdf on the forward-kinematics
    node's ``configuration`` (its joint values are the URDF's; reliable, so
    robot_state_publisher's default-QoS subscription is served) and RViz with its
    rviz/<robot>.rviz.  Arguments: ``rviz`` (true | false).  The stack itself runs beside it
    (sim.launch.py / hardware.launch.py, or the bringup)."""
    import os

    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.conditions import IfCondition
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    share = get_package_share_directory(package)
    urdf_file = os.path.join(share, "urdf", f"{robot}.urdf")
    rviz_file = os.path.join(share, "rviz", f"{robot}.rviz")
    with open(urdf_file, encoding="utf-8") as fh:
        description = fh.read()
    return LaunchDescription([
        DeclareLaunchArgument("rviz", default_value="true", description="start RViz with the robot's config"),
        Node(package="robot_state_publisher", executable="robot_state_publisher", namespace=robot, output="screen",
             parameters=[{"robot_description": description}], remappings=[("joint_states", "configuration")]),
        Node(package="rviz2", executable="rviz2", output="screen", arguments=["-d", rviz_file],
             condition=IfCondition(LaunchConfiguration("rviz"))),
    ])

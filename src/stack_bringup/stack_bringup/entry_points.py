"""Console-script entry points bound to one robot, so that a robot's bringup package
exposes ``ros2 run <robot>_control <node>`` without a copy of any node:

    trajectory, forward_kinematics, controller, bridge, sim_device, bringup = for_robot("fivebar")

Each returned function is the node's ``main()`` with the ``robot`` parameter
defaulting to that robot (``--ros-args -p robot:=...`` still overrides it).
"""
from __future__ import annotations

import sys

from ros_plumbing import stop_signals


def for_robot(robot: str):
    # each node's first act is to take over SIGINT/SIGTERM (ros_plumbing.stop_signals),
    # before its imports: a Ctrl-C of the launch during them must end it cleanly too
    def trajectory():
        stop_signals.install()
        from pose_control.trajectory_node import main
        return main(sys.argv, default_robot=robot)

    def forward_kinematics():
        stop_signals.install()
        from pose_control.forward_kinematics_node import main
        return main(sys.argv, default_robot=robot)

    def controller():
        stop_signals.install()
        from pose_control.controller_node import main
        return main(sys.argv, default_robot=robot)

    def bridge():
        stop_signals.install()
        from hw_bridge.bridge_node import main
        return main(sys.argv, default_robot=robot)

    def sim_device():
        from hw_bridge.device_main import main
        return main(sys.argv[1:], default_robot=robot)

    def bringup():
        from .bringup import main
        return main(sys.argv[1:], default_robot=robot)

    return trajectory, forward_kinematics, controller, bridge, sim_device, bringup

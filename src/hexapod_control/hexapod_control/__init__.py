"""Bringup of the hexapod: `ros2 run hexapod_control <node>` runs the generic pose_control /
hw_bridge node with the `robot` parameter defaulting to `hexapod`."""
from stack_bringup.entry_points import for_robot

trajectory, forward_kinematics, controller, bridge, sim_device, bringup = for_robot("hexapod")

"""Bringup of the fivebar: `ros2 run fivebar_control <node>` runs the generic pose_control /
hw_bridge node with the `robot` parameter defaulting to `fivebar`."""
from stack_bringup.entry_points import for_robot

trajectory, forward_kinematics, controller, bridge, sim_device, bringup = for_robot("fivebar")

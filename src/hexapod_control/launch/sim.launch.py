"""`ros2 launch hexapod_control sim.launch.py [controller:=...] [mode:=realtime|lockstep]`
"""
import os

from ament_index_python.packages import get_package_share_directory

from stack_bringup.launch_description import stack_launch_description


def generate_launch_description():
    params = os.path.join(get_package_share_directory("hexapod_control"), "config", "hexapod.yaml")
    return stack_launch_description("hexapod", "hexapod_control", "sim", params)

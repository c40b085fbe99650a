"""`ros2 launch hexapod_control view.launch.py [rviz:=false]` - the hexapod in RViz, beside a running stack:
robot_state_publisher with urdf/hexapod.urdf on /hexapod/configuration, and RViz with rviz/hexapod.rviz
(the robot model from /hexapod/robot_description; a MarkerArray display of /hexapod/markers, which
the forward_kinematics node publishes without robot_state_publisher, is in the config, off).
"""
from stack_bringup.launch_description import view_launch_description


def generate_launch_description():
    return view_launch_description("hexapod", "hexapod_control")

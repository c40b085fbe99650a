"""`ros2 launch fivebar_control view.launch.py [rviz:=false]` - the fivebar in RViz, beside a running stack:
robot_state_publisher with urdf/fivebar.urdf on /fivebar/configuration, and RViz with rviz/fivebar.rviz
(the robot model from /fivebar/robot_description; a MarkerArray display of /fivebar/markers, which
the forward_kinematics node publishes without robot_state_publisher, is in the config, off).
"""
from stack_bringup.launch_description import view_launch_description


def generate_launch_description():
    return view_launch_description("fivebar", "fivebar_control")

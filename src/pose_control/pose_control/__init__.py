"""pose_control: the robot-agnostic rclpy nodes of the pose-space loop (docs/INTERFACES.md).

* ``trajectory_node``         - the reference (chi_d, chi_dot_d, chi_ddot_d), one sample ahead
* ``forward_kinematics_node`` - joint_states -> pose (chi, chi_dot, rho, rho_dot), configuration,
                                markers
* ``controller_node``         - pose + desired -> effort_command, with any of the seven laws
* ``replan``                  - the move back onto the path after a pause (ROS-free)
* ``robot_view``              - the robots' kinematic trees (ROS-free): the URDF files of the
                                robot packages, the configuration's extra joints, the markers' poses
* ``markers``                 - the MarkerArray of the forward-kinematics node

The robot is a parameter; the maths is ``robot_models``, the shared node plumbing
``ros_plumbing``.  The bridge (``hw_bridge``) and the bringup (``stack_bringup``) are
packages of their own.
"""

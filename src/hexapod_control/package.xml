<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hexapod_control</name>
  <version>0.1.0</version>
  <description>Bringup of the Quanser 6-3-PUS Hexapod: configuration, launch files and ros2 run entry points.</description>
  <maintainer email="maintainers@parallel-robots.example.org">Pose-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>stack_bringup</exec_depend>
  <exec_depend>pose_control</exec_depend>
  <exec_depend>hw_bridge</exec_depend>
  <exec_depend>robot_models</exec_depend>
  <!-- view.launch.py (a full ROS 2 install) -->
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>rviz2</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

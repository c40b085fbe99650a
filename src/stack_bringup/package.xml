<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>stack_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the pose-space control stack: starts the bridge and the pose_control nodes as separate processes, records the run to MCAP (the record executable) and writes the report from the recording; the launch description and the per-robot entry points that the robot packages use.</description>
  <maintainer email="maintainers@parallel-robots.example.org">Pose-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>robot_models</exec_depend>
  <exec_depend>ros_plumbing</exec_depend>
  <exec_depend>pose_control</exec_depend>
  <exec_depend>hw_bridge</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- MCAP files: the pip package mcap (requirements.txt; no rosdep key), mcap-ros2-support for the tests -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rehab_live</name>
  <version>0.1.0</version>
  <description>Live view: the contract topics on a Foxglove WebSocket server (foxglove-sdk), decimated</description>
  <maintainer email="rehab-nn-control@example.com">rehab-nn-control team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rehab_node_base</exec_depend>
  <exec_depend>rehab_config</exec_depend>
  <exec_depend>rehab_msgs_py</exec_depend>
  <exec_depend>rehab_mujoco</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <!-- no rosdep keys for these: pip install foxglove-sdk==0.30.3 rosbags==0.11.9
       (pyproject.toml pins them) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rehab_node_base</name>
  <version>0.1.0</version>
  <description>What every rehab node shares: parameters, diagnostics, readiness, spin loop</description>
  <maintainer email="rehab-nn-control@example.com">rehab-nn-control team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rehab_config</exec_depend>
  <exec_depend>rehab_analysis</exec_depend>
  <exec_depend>rehab_safety</exec_depend>
  <exec_depend>rehab_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

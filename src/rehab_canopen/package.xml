<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rehab_canopen</name>
  <version>0.1.0</version>
  <description>CiA 402 drives over CANopen: a backend of the robot side (no rclpy), and emulated drives on the simulated arm</description>
  <maintainer email="rehab-nn-control@example.com">rehab-nn-control team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rehab_config</exec_depend>
  <exec_depend>rehab_hardware</exec_depend>
  <exec_depend>rehab_node_base</exec_depend>
  <exec_depend>rehab_plant</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pip: canopen, python-can, msgpack (udp_multicast) -->
  <exec_depend>python3-can</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

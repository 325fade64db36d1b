<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rehab_sweep</name>
  <version>0.1.0</version>
  <description>Parameter sweeps over the offline engine, in process or on Dask, and their maps</description>
  <maintainer email="rehab-nn-control@example.com">rehab-nn-control team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rehab_closed_loop</exec_depend>
  <exec_depend>rehab_bringup</exec_depend>
  <exec_depend>rehab_analysis</exec_depend>
  <exec_depend>rehab_config</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

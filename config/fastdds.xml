<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS defaults for every writer of our nodes (rehab_node_base.node.run_nodes points
  FASTRTPS_DEFAULT_PROFILES_FILE here unless it is already set).  ROS QoS (reliability,
  history, depth, durability) still comes from the code; only what ROS has no QoS for is
  set here.

  heartbeatPeriod 100 ms (Fast DDS default: 3 s).  A reliable reader delivers in order,
  so one lost sample (a shared-memory port full while the reader's process was starved
  on a loaded machine) holds back every later sample until the writer's next heartbeat
  lets the reader ask for it again.  Measured here (bench/dds_repair.py, a 1 kHz
  writer and a reader stopped for 1 s): caught up 1.7 s after it resumed with the
  default, 3 ms with 50 ms.  docs/reference/clocks.md, "DDS: a lost sample is repaired quickly".
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="rehab_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>

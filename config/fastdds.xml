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

  leaseDuration 4 s, announced every 0.5 s (Fast DDS default: 20 s, every 3 s).  A
  node whose process died (kill -9) leaves the graph only when its lease expires; until
  then its endpoints are still listed, and a restarted node (rehab_bringup.respawn)
  would be a second publisher on its topics.  bringup restarts it once the dead one is
  gone.  A process must be unscheduled for 4 s before its peers drop it.

  Readers keep Fast DDS's limits (a KEEP_ALL reader, the recorder's, holds at most 5000
  samples).  Raised to 30000, a recorder that fell behind paid for each new sample in
  proportion to those waiting: its receive thread took a third of a core (docs/
  reference/clocks.md, "The recorder").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="rehab_default_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>4</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="rehab_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>

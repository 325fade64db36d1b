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

  Readers: at most 30000 samples held per topic (Fast DDS default: 5000).  The
  recorder's readers are KEEP_ALL; Fast DDS then caps a reader's history at max_samples,
  and a recorder that fell 5 s behind at 1 kHz (a loaded machine starves it below the
  real-time nodes) had every later sample refused and lost (a 1 kHz writer, a reader
  that takes nothing for 8 s: 5000 of 8000 kept with the default, 8000 with this).
  30 s of one topic at 1 kHz; keep-last readers are still bounded by their depth, and
  the history grows only as samples wait (allocated on demand).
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
  <data_reader profile_name="rehab_default_reader" is_default_profile="true">
    <topic>
      <resourceLimitsQos>
        <max_samples>30000</max_samples>
        <max_samples_per_instance>30000</max_samples_per_instance>
      </resourceLimitsQos>
    </topic>
  </data_reader>
</profiles>

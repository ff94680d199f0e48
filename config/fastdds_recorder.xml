<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the recorder (exo_tools recorder loads it itself unless
  FASTRTPS_DEFAULT_PROFILES_FILE is already set; docs/BAGS.md "Recording").

  A Fast DDS data reader keeps at most 5000 samples by default, whatever history depth the
  ROS subscription asks for. The recorder runs below the control nodes, and on a machine at
  its real-time limit it has been starved for 2.6 to 5.1 s at a time; what arrives meanwhile
  waits in its readers until the next batch takes it. max_samples is how many each recorded
  topic can hold: 40000 = 20 s at 2 kHz (about 0.5 KiB a held message, allocated only while
  a backlog exists). The recorder asks for this depth, read from this file.
  Only data readers are changed; ROS QoS (reliability, durability, depth) still applies.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="exo_recorder_reader" is_default_profile="true">
    <topic>
      <resourceLimitsQos>
        <max_samples>40000</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>40000</max_samples_per_instance>
        <allocated_samples>100</allocated_samples>
      </resourceLimitsQos>
    </topic>
  </data_reader>
</profiles>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>exo_tools</name>
  <version>0.1.0</version>
  <description>Reference trajectories, MCAP recorder, offline simulation, bag replay and identification for the PMA exoskeleton rig.</description>
  <maintainer email="rig-software@example.org">Exoskeleton rig software team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>exo_msgs</exec_depend>
  <exec_depend>exo_rig</exec_depend>
  <exec_depend>exo_sim</exec_depend>
  <exec_depend>exo_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The bag library's general codec and type hashes (rosbags' typestore: exact CDR for
       the types exo_rig.codec does not cover, RIHS01 hashes equal to ament's). From PyPI
       (requirements.txt) where the distribution has no package for it. -->
  <exec_depend>python3-rosbags</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

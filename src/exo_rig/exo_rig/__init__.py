"""The rig contract shared by every node, bag and tool of the PMA exoskeleton rig.

What a controller, a simulated plant and a hardware bridge must agree on lives here and
nowhere else:

- ``exo_rig.contract``: joint names, topic names and types, QoS rows, units, stamps;
- ``exo_rig.config``: the configuration schema and its one loader;
- ``exo_rig.codec``: the one codec of the rig's messages (CDR of the flat streams and of
  the reference windows), pure Python, shared by the nodes and the bags;
- ``exo_rig.command_gate``: what a rig does with the commands it receives (acceptance,
  clipping, newest wins, the command timeout and the safe state);
- ``exo_rig.qos``, ``exo_rig.params``, ``exo_rig.nodes``: the ROS side (QoS profiles,
  parameter tables, node plumbing);
- ``exo_rig.bridge_template`` and ``exo_rig.bridge_driver``: the hardware bridge template
  (``ros2 run exo_rig bridge_template``) and the driver interface it runs on.

Nothing here simulates the leg's model, so the controller installs with this package and
the interfaces alone.
"""

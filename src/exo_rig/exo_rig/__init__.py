"""The rig contract shared by every node, bag and tool of the PMA exoskeleton rig.

What a controller, a simulated plant and a hardware bridge must agree on lives here and
nowhere else: the configuration schema and its one loader (``exo_rig.config``), and the
codec of the rig's messages, shared by the nodes and the bags (``exo_rig.codec``, pure
Python), and the ROS side of the topic contract (``exo_rig.ros_common``: QoS, time
stamps, node plumbing). Nothing here simulates anything, so the controller
installs with this package and the interfaces alone.
"""

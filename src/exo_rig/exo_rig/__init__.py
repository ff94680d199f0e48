"""The rig contract shared by every node, bag and tool of the PMA exoskeleton rig: what a
controller, a simulated plant and a hardware bridge must agree on lives here and nowhere else
(its modules: docs/ARCHITECTURE.md). Nothing here simulates the leg's model, so the controller
installs with this package and the interfaces alone.
"""

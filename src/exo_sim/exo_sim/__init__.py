"""Simulated PMA exoskeleton rig: the model core (no ROS) and the plant node."""

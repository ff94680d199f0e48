"""Trajectories, bags, offline simulation, replay and identification, and the tool nodes."""

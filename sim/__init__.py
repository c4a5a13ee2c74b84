"""Simulation: the pybullet world, cameras, the sim driver and robot-side protocol simulators."""

"""Perception evaluation on simulated scenes: the harness behind ``qdgrasp bench perception``."""

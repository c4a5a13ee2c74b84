"""ROS 2 (Jazzy) adapter for the mission executive: optional, imported by nothing else in qdgrasp."""

"""Bridges: processes that play the robot side of a platform's wire protocol on a real controller.

Where ``qdgrasp sim-server`` answers the driver in simulation, a bridge answers it on hardware, so the driver and
its checks are the same in both. ``ur_rtde``: the ``joint`` LCM protocol to a Universal Robots controller (RTDE).
"""

"""Transports that real robots (or their standard bridges) speak: LCM over UDP multicast and CAN via python-can.

``links.py`` holds both ends of each protocol: the robot-side simulators in ``sim/`` use the same code the drivers
use, so the bytes on the wire are the same whichever end is tested.
"""

"""UR5 + SIH driver: the arm over LCM (joint command/status types of qdgrasp), the hand over CAN."""

from qdgrasp.platforms.driver import Driver


class UR5SIHDriver(Driver):
    """Universal Robots UR5 (CB3) with a Schunk SIH 5-finger hand."""

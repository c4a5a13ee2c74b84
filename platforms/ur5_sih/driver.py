"""UR5 + SIH driver: the arm over qdgrasp's joint LCM messages, the SIH hand over CAN (frames: README.md)."""

from qdgrasp.platforms.transport_driver import TransportDriver


class UR5SIHDriver(TransportDriver):
    """Universal Robots UR5 (CB3) with a Schunk SIH 5-finger hand; endpoints configured in platform.yaml."""

"""FR3 driver: the arm through drake-franka-driver's LCM bridge, the hand over qdgrasp's joint LCM messages."""

from qdgrasp.platforms.transport_driver import TransportDriver


class FR3Driver(TransportDriver):
    """Franka FR3 + Franka Hand: lcmt_panda_command/status on <robot>_cmd/<robot>_status (default franka_0).

    Everything protocol-specific is configured in platform.yaml; the streaming, the safety checks and the fault
    handling are the shared TransportDriver's.
    """

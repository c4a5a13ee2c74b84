"""FR3 driver: the arm over drake's LCM types (lcmt_panda_command/status), the hand over LCM."""

from qdgrasp.platforms.driver import Driver


class FR3Driver(Driver):
    """Franka FR3 + Franka Hand through the drake-franka-driver LCM bridge."""

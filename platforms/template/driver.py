"""Driver of the new platform.

If your robot speaks one of the shipped protocols (drake_panda or joint over LCM, sih over CAN), configure
``driver.transports`` in platform.yaml and keep this class as it is. Otherwise subclass ``Driver`` and implement
its ``_`` hooks; the base class keeps the safety checks (limits, start state, state freshness).
"""

from qdgrasp.platforms.transport_driver import TransportDriver


class TemplateDriver(TransportDriver):
    """Rename me, and update ``driver.class`` in platform.yaml to match."""

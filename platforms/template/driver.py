"""Driver of the new platform: subclass ``Driver`` and speak your robot's protocol.

The base class owns the safety checks; implement the transport here. See the fr3 and ur5_sih folders.
"""

from qdgrasp.platforms.driver import Driver


class TemplateDriver(Driver):
    """Rename me, and update ``driver.class`` in platform.yaml to match."""

"""Platform plugins: config schema, discovery, robot description, kinematics, collision, gripper, driver base."""

from qdgrasp.platforms.loader import available, discover, first_platform, load_platform, with_repertoires
from qdgrasp.platforms.platform import JointLimits, Platform

__all__ = ["JointLimits", "Platform", "available", "discover", "first_platform", "load_platform", "with_repertoires"]

"""Platform plugins: config schema, discovery, robot description, kinematics, collision, gripper, driver base."""

from qdgrasp.platforms.loader import available, discover, load_platform
from qdgrasp.platforms.platform import JointLimits, Platform

__all__ = ["JointLimits", "Platform", "available", "discover", "load_platform"]

"""qdgrasp: plug-and-play, vision-based grasping with Quality-Diversity repertoires.

The repository keeps one top-level folder per layer (platforms/, skills/, perception/, sim/, objects/); installed,
those folders are the sub-packages ``qdgrasp.platforms``, ``qdgrasp.skills``, ... This package itself holds only what
every layer shares: the version and the exception hierarchy.
"""

from qdgrasp.errors import QDGraspError

__version__ = "0.1.0"
__all__ = ["QDGraspError", "__version__"]

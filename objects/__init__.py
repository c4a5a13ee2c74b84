"""The object catalogue: one folder per object (metadata YAML + mesh) and the loader every other part uses.

``catalogue()`` lists the objects, ``load_object(name)`` returns an immutable ``ObjectModel`` (mesh, mass, centre of
mass and inertia from the geometry, convex collision parts, symmetries, friction, colour) and ``object_urdf(obj)``
a pybullet-loadable URDF of it, ``rest_pose(obj)`` where it rests on a table. See docs/objects.md.
"""

from qdgrasp.objects.catalogue import catalogue, load_object
from qdgrasp.objects.geometry import ConvexPart
from qdgrasp.objects.model import ObjectModel, SymmetryGroup
from qdgrasp.objects.placement import rest_pose
from qdgrasp.objects.urdf import object_urdf

__all__ = ["ConvexPart", "ObjectModel", "SymmetryGroup", "catalogue", "load_object", "object_urdf", "rest_pose"]

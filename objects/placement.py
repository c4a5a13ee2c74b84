"""Where a catalogue object rests on a table: the pose the simulation, the benchmarks and training put it in.

A property of the object's geometry (its mesh and oriented bounding box), so it lives with the objects rather than
with any one user of it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from qdgrasp.objects.model import ObjectModel


def rest_pose(
    obj: ObjectModel,
    xy=(0.55, 0.0),
    yaw: float = 0.0,
    table_height: float = 0.0,
    stance: str = "mesh",
    face: int | None = None,
) -> np.ndarray:
    """The object frame resting on the table at ``xy`` with ``yaw``, its lowest vertex on the table top.

    ``stance``: "mesh" keeps the mesh's own up axis (how YCB objects stand); "edge" stands a flat object on its long
    edge, thinnest side facing world y, so a parallel gripper closing along y can hold it (the pudding box).
    ``face``, if given, overrides ``stance``: the object on that stable face (``objects.faces``).
    """
    R = np.eye(3)
    if face is not None:
        from qdgrasp.objects.faces import stable_faces

        faces = stable_faces(obj)
        if not 0 <= face < len(faces):
            raise ValueError(f"{obj.name} has {len(faces)} stable faces (0..{len(faces) - 1}); found face {face}")
        R = np.array(faces[face].R_rest)
    elif stance == "edge":
        obb = obj.mesh.bounding_box_oriented.primitive
        thin, mid, long = np.argsort(obb.extents)
        R_W_obb = np.zeros((3, 3))
        R_W_obb[1, thin], R_W_obb[0, long], R_W_obb[2, mid] = 1.0, 1.0, 1.0
        if np.linalg.det(R_W_obb) < 0:
            R_W_obb[0] *= -1
        R = R_W_obb @ obb.transform[:3, :3].T
    elif stance != "mesh":
        raise ValueError(f"stance must be 'mesh' or 'edge'; found {stance!r}")
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ R
    T[:3, 3] = [xy[0], xy[1], table_height - (obj.mesh.vertices @ T[:3, :3].T)[:, 2].min() + 1e-4]
    return T

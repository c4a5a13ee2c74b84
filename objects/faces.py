"""The faces an object rests on: its stable poses on a plane, up to its symmetry.

From trimesh's quasi-static analysis (``trimesh.poses.compute_stable_poses``: the probability that the object
dropped at random comes to rest on each face of its convex hull). Poses whose support normals agree within
``MERGE_DEG`` up to the object's symmetry are one face (their probabilities add: the facets of a can's side, a mug
on its side with the handle a few degrees apart); faces with a total probability under ``MIN_PROBABILITY`` are left
out. Faces are numbered by decreasing probability. A face is named by its support normal in the object frame: the
object-frame direction that points down (world -z) when the object rests on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING

import numpy as np
import trimesh

if TYPE_CHECKING:
    from qdgrasp.objects.model import ObjectModel

MIN_PROBABILITY = 0.05
MERGE_DEG = 15.0
SYMMETRY_STEPS = 36  # angles per continuous symmetry axis when comparing normals (10 degrees apart)


@dataclass(frozen=True, eq=False)
class Face:
    index: int
    normal: np.ndarray  # (3,) unit support normal, object frame
    R_rest: np.ndarray  # (3,3) a rotation object -> world that rests the object on this face (trimesh's)
    probability: float  # of the merged poses


@cache
def _faces(name: str) -> tuple[Face, ...]:
    from qdgrasp.objects import load_object

    obj = load_object(name)
    transforms, probs = trimesh.poses.compute_stable_poses(obj.mesh, center_mass=obj.com)
    rots = _symmetry_rotations(obj)
    groups: list[list] = []  # [normal, R_rest, probability]
    for T, p in sorted(zip(transforms, probs, strict=True), key=lambda tp: -tp[1]):
        n = T[:3, :3].T @ [0.0, 0.0, -1.0]
        for g in groups:
            if _angle(rots, g[0], n) < np.radians(MERGE_DEG):
                g[2] += float(p)
                break
        else:
            groups.append([n / np.linalg.norm(n), T[:3, :3].copy(), float(p)])
    kept = sorted((g for g in groups if g[2] >= MIN_PROBABILITY), key=lambda g: -g[2])
    return tuple(Face(i, _ro(n), _ro(R), p) for i, (n, R, p) in enumerate(kept))


def stable_faces(obj: ObjectModel | str) -> tuple[Face, ...]:
    """The object's resting faces, most probable first (computed once per object)."""
    return _faces(obj if isinstance(obj, str) else obj.name)


def face_of(obj: ObjectModel | str, T_W_O: np.ndarray) -> int:
    """The face an object at pose ``T_W_O`` rests on: the one whose support normal, up to the object's symmetry,
    is closest to world -z."""
    faces = stable_faces(obj)
    down = np.asarray(T_W_O, float)[:3, :3].T @ [0.0, 0.0, -1.0]
    rots = _symmetry_rotations(_model(obj))
    return int(np.argmin([_angle(rots, f.normal, down) for f in faces]))


def tilt_from_face(obj: ObjectModel | str, T_W_O: np.ndarray, face: int) -> float:
    """Radians between world -z and face ``face``'s support normal at ``T_W_O`` (up to symmetry)."""
    down = np.asarray(T_W_O, float)[:3, :3].T @ [0.0, 0.0, -1.0]
    return float(_angle(_symmetry_rotations(_model(obj)), stable_faces(obj)[face].normal, down))


def _model(obj):
    from qdgrasp.objects import load_object

    return load_object(obj) if isinstance(obj, str) else obj


def _symmetry_rotations(obj: ObjectModel) -> np.ndarray:
    return obj.symmetry.transforms(SYMMETRY_STEPS if len(obj.symmetry.axes) else 1)[:, :3, :3]


def _angle(rots: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """The smallest angle between ``b`` and ``a`` mapped by any of the symmetry rotations."""
    cos = (rots @ np.asarray(a, float)) @ (np.asarray(b, float) / np.linalg.norm(b))
    return float(np.arccos(np.clip(cos.max(), -1.0, 1.0)))


def _ro(a) -> np.ndarray:
    a = np.array(a, float)
    a.setflags(write=False)
    return a

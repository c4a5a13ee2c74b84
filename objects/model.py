"""The immutable, loaded form of a catalogue object (what simulation, perception and grasping consume)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from qdgrasp.objects.geometry import ConvexPart, rotation_matrix
from qdgrasp.objects.schema import Friction


@dataclass(frozen=True, eq=False)
class SymmetryGroup:
    """Rotations about ``centre`` that map the shape onto itself, all in the object frame.

    ``rotations`` is the closed discrete group (identity first); ``axes`` are the continuous symmetry axes through
    ``centre``. The transform of a rotation R is ``p -> centre + R (p - centre)``.
    """

    centre: np.ndarray
    rotations: np.ndarray
    axes: np.ndarray

    @property
    def trivial(self) -> bool:
        return len(self.rotations) == 1 and len(self.axes) == 0

    def transforms(self, steps: int = 8) -> np.ndarray:
        """Symmetry transforms ``T_O_O'`` (n, 4, 4): the discrete group times ``steps`` angles per continuous axis."""
        angles = np.arange(steps) * (2 * np.pi / steps)
        continuous = []
        for combo in itertools.product(angles, repeat=len(self.axes)):
            r = np.eye(3)
            for axis, angle in zip(self.axes, combo, strict=True):
                r = rotation_matrix(axis=list(axis), angle=float(angle)) @ r
            continuous.append(r)
        rots = [c @ d for c in continuous for d in self.rotations]  # product(repeat=0) yields the identity once
        T = np.tile(np.eye(4), (len(rots), 1, 1))
        T[:, :3, :3] = rots
        T[:, :3, 3] = self.centre - np.einsum("nij,j->ni", T[:, :3, :3], self.centre)
        return T


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """One object, in its object frame (the frame of its mesh file, metres).

    Arrays are read-only; ``mesh`` is shared by every caller of ``load_object``: ``copy()`` it before changing it.
    ``inertia`` is about ``com``, along the object axes, computed from the closed volume (``inertia_method``) at
    uniform density ``mass / volume``.
    """

    name: str
    aliases: tuple[str, ...]
    description: str
    folder: Path
    ycb_id: str | None
    mesh_file: Path
    mesh: trimesh.Trimesh
    mass: float
    volume: float
    extents: np.ndarray
    bounds: np.ndarray
    diameter: float
    com: np.ndarray
    inertia: np.ndarray
    inertia_method: str
    collision: tuple[ConvexPart, ...]
    collision_method: str
    symmetry: SymmetryGroup
    friction: Friction
    rgba: tuple[float, float, float, float]

    @property
    def density(self) -> float:
        """kg/m^3 of the uniform solid the inertia assumes."""
        return self.mass / self.volume

    @property
    def principal_inertia(self) -> np.ndarray:
        """Principal moments (ascending), kg m^2."""
        return np.linalg.eigvalsh(self.inertia)

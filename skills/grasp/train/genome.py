"""The genome: three Cartesian via-points in the object frame, plus a synergy gene for multi-synergy hands.

Two encodings, all genes in [-1, 1], the synergy gene last and only where the gripper has several synergies:
``GenomeSpace`` ("compact", the default) and ``EulerGenomeSpace`` ("published", Huber et al. 2023).
Both place the descriptor grid on the object's bounding box grown by ``margin`` (object-relative bounds).

Compact layout (13 genes):

- 0-2: prehension position, mapped linearly into the object's bounding box grown by ``margin``;
- 3-5: prehension orientation, a rotation vector (radius <= pi: the cube is mapped onto the ball, so each
  orientation has one encoding, unlike the published 3 Euler angles in [-2 pi, 2 pi]) applied to a top-down TCP;
- 6-8: approach via-point: ``approach_min..approach_max`` behind the prehension pose along the TCP's z axis,
  plus a lateral offset of up to ``lateral`` in the TCP's x-y plane; same orientation as the prehension;
- 9-11: lift via-point: ``lift_min..lift_max`` above the prehension point, +-``lateral`` across: "above" is
  ``up_O``, world up in the object frame at ``O_sim`` (the object's z when it stands on its mesh's base; sideways
  for a mug on its side, where lifting along the object's z would drag it over the table);
- 12: synergy index.

Published layout (19 genes): for approach, prehension and lift in turn, xyz mapped linearly into the object's box
grown by ``reach`` and three Euler angles in [-2 pi, 2 pi] (redundant: many genomes, one pose); 18: synergy index.
Each via-point has its own orientation, so most random genomes do not grasp: the sparse-reward regime ME-scs was
designed for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # TCP z pointing down the object's z axis


@dataclass(frozen=True)
class _Space:
    """What both encodings share: the object's box, the synergies (uniform over the last gene), the descriptor
    grid, sampling."""

    bounds_O: np.ndarray  # (2,3) object bounding box in the object frame
    synergies: tuple[str, ...]
    margin: float = 0.02  # the descriptor grid covers the bounding box grown by this

    POSE_GENES = 0

    @property
    def dim(self) -> int:
        return self.POSE_GENES + (1 if len(self.synergies) > 1 else 0)

    @property
    def descriptor_box(self) -> np.ndarray:
        return np.array([self.bounds_O[0] - self.margin, self.bounds_O[1] + self.margin])

    def random(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, size=(n, self.dim))

    def _with_synergy(self, g: np.ndarray, synergy: str | None) -> np.ndarray:
        if len(self.synergies) > 1:
            k = self.synergies.index(synergy or self.synergies[0])
            g[self.POSE_GENES] = 2.0 * (k + 0.5) / len(self.synergies) - 1.0
        if np.any(np.abs(g) > 1.0 + 1e-9):
            raise ValueError("pose outside the genome's box")
        return g

    def _synergy(self, g: np.ndarray) -> str:
        if len(self.synergies) == 1:
            return self.synergies[0]
        n = len(self.synergies)
        return self.synergies[min(int((g[self.POSE_GENES] + 1.0) / 2.0 * n), n - 1)]


@dataclass(frozen=True)
class GenomeSpace(_Space):
    """The compact encoding (the module docstring has the layout)."""

    POSE_GENES = 12
    approach_min: float = 0.05
    approach_max: float = 0.15
    lateral: float = 0.03
    lift_min: float = 0.10
    lift_max: float = 0.25
    up_O: tuple[float, float, float] = (0.0, 0.0, 1.0)  # world up in the object frame: the lift's direction

    @property
    def box(self) -> np.ndarray:
        """Where the prehension point lies: the descriptor grid's box."""
        return self.descriptor_box

    @property
    def R_up(self) -> np.ndarray:
        """The lift's frame: z along ``up_O``, the identity when ``up_O`` is the object's z."""
        return _z_to(np.asarray(self.up_O, float))

    def encode(
        self,
        prehension_O: np.ndarray,
        approach: float = 0.1,
        lift: float = 0.15,
        synergy: str | None = None,
    ) -> np.ndarray:
        """The genome whose prehension pose is ``prehension_O`` (4x4, object frame), approaching straight along
        the TCP axis from ``approach`` m and lifting ``lift`` m straight up: to seed a search with known grasps."""
        lo, hi = self.box
        g = np.zeros(self.dim)
        g[0:3] = 2.0 * (prehension_O[:3, 3] - lo) / (hi - lo) - 1.0
        g[3:6] = Rotation.from_matrix(prehension_O[:3, :3] @ TOP_DOWN.T).as_rotvec() / np.pi
        g[6] = 2.0 * (approach - self.approach_min) / (self.approach_max - self.approach_min) - 1.0
        g[9] = 2.0 * (lift - self.lift_min) / (self.lift_max - self.lift_min) - 1.0
        return self._with_synergy(g, synergy)

    def with_orientation(self, genomes: np.ndarray, R_O_TCP: np.ndarray) -> np.ndarray:
        """``genomes`` with their orientation genes set so that they decode to ``R_O_TCP`` (n,3,3)."""
        out = np.array(genomes, float)
        out[:, 3:6] = Rotation.from_matrix(R_O_TCP @ TOP_DOWN.T).as_rotvec() / np.pi
        return out

    def decode(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
        """Approach, prehension and lift TCP poses ``T_O_TCP`` (object frame) and the synergy name."""
        g = np.clip(np.asarray(g, float), -1.0, 1.0)
        lo, hi = self.box
        p = lo + (g[0:3] + 1.0) / 2.0 * (hi - lo)
        rv = g[3:6] * np.pi / max(1.0, float(np.linalg.norm(g[3:6])))
        R = Rotation.from_rotvec(rv).as_matrix() @ TOP_DOWN
        P = np.eye(4)
        P[:3, :3], P[:3, 3] = R, p
        back = self.approach_min + (g[6] + 1.0) / 2.0 * (self.approach_max - self.approach_min)
        A = P.copy()
        A[:3, 3] = p + R @ np.array([g[7] * self.lateral, g[8] * self.lateral, -back])
        L = P.copy()
        up = self.lift_min + (g[9] + 1.0) / 2.0 * (self.lift_max - self.lift_min)
        L[:3, 3] = p + self.R_up @ np.array([g[10] * self.lateral, g[11] * self.lateral, up])
        return A, P, L, self._synergy(g)


@dataclass(frozen=True)
class EulerGenomeSpace(_Space):
    """The published encoding: three independent poses, xyz in a box around the object, XYZ Euler angles."""

    POSE_GENES = 18
    reach: float = 0.10  # via-points lie in the bounding box grown by this
    up_O: tuple[float, float, float] = (0.0, 0.0, 1.0)  # world up in the object frame (``encode``'s lift)

    @property
    def box(self) -> np.ndarray:
        return np.array([self.bounds_O[0] - self.reach, self.bounds_O[1] + self.reach])

    def encode(
        self,
        prehension_O: np.ndarray,
        approach: float = 0.1,
        lift: float = 0.15,
        synergy: str | None = None,
    ) -> np.ndarray:
        """The genome approaching ``prehension_O`` along its TCP axis from ``approach`` m and lifting ``lift`` m."""
        lo, hi = self.box
        R, p = prehension_O[:3, :3], prehension_O[:3, 3]
        angles = Rotation.from_matrix(R).as_euler("xyz") / (2.0 * np.pi)
        g = np.zeros(self.dim)
        for i, x in enumerate((p - approach * R[:, 2], p, p + lift * np.asarray(self.up_O, float))):
            g[6 * i : 6 * i + 3] = 2.0 * (x - lo) / (hi - lo) - 1.0
            g[6 * i + 3 : 6 * i + 6] = angles
        return self._with_synergy(g, synergy)

    def with_orientation(self, genomes: np.ndarray, R_O_TCP: np.ndarray) -> np.ndarray:
        out = np.array(genomes, float)
        angles = Rotation.from_matrix(R_O_TCP).as_euler("xyz") / (2.0 * np.pi)
        for i in range(3):
            out[:, 6 * i + 3 : 6 * i + 6] = angles
        return out

    def decode(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
        g = np.clip(np.asarray(g, float), -1.0, 1.0)
        lo, hi = self.box
        poses = []
        for i in range(3):
            T = np.eye(4)
            T[:3, 3] = lo + (g[6 * i : 6 * i + 3] + 1.0) / 2.0 * (hi - lo)
            T[:3, :3] = Rotation.from_euler("xyz", 2.0 * np.pi * g[6 * i + 3 : 6 * i + 6]).as_matrix()
            poses.append(T)
        return poses[0], poses[1], poses[2], self._synergy(g)


SPACES = {"compact": GenomeSpace, "published": EulerGenomeSpace}
ENCODINGS = tuple(SPACES)


def genome_space(
    encoding: str, bounds_O: np.ndarray, synergies: tuple[str, ...], up_O=(0.0, 0.0, 1.0)
) -> GenomeSpace | EulerGenomeSpace:
    if encoding not in SPACES:
        raise ValueError(f"unknown genome encoding '{encoding}'; choose one of {', '.join(ENCODINGS)}")
    up = np.asarray(up_O, float)
    return SPACES[encoding](bounds_O, synergies, up_O=tuple(map(float, up / np.linalg.norm(up))))


def _z_to(u: np.ndarray) -> np.ndarray:
    """The smallest rotation taking z onto the unit vector ``u`` (exactly the identity for z itself)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, u)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.eye(3) if u[2] > 0 else np.diag([1.0, -1.0, -1.0])
    return Rotation.from_rotvec(axis / s * np.arctan2(s, float(u @ z))).as_matrix()

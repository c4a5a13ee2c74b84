"""The genome: three Cartesian via-points in the object frame, plus a synergy gene for multi-synergy hands.

All genes lie in [-1, 1]. Layout (13 genes, the last only used when the gripper has several synergies):

- 0-2: prehension position, mapped linearly into the object's bounding box grown by ``margin``;
- 3-5: prehension orientation, a rotation vector (radius <= pi: the cube is mapped onto the ball, so each
  orientation has one encoding, unlike the published 3 Euler angles in [-2 pi, 2 pi]) applied to a top-down TCP;
- 6-8: approach via-point: ``approach_min..approach_max`` behind the prehension pose along the TCP's z axis,
  plus a lateral offset of up to ``lateral`` in the TCP's x-y plane; same orientation as the prehension;
- 9-11: lift via-point: ``lift_min..lift_max`` above the prehension point (object frame z), +-``lateral`` in x-y;
- 12: synergy index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # TCP z pointing down the object's z axis


@dataclass(frozen=True)
class GenomeSpace:
    bounds_O: np.ndarray  # (2,3) object bounding box in the object frame
    synergies: tuple[str, ...]
    margin: float = 0.02
    approach_min: float = 0.05
    approach_max: float = 0.15
    lateral: float = 0.03
    lift_min: float = 0.10
    lift_max: float = 0.25

    @property
    def dim(self) -> int:
        return 12 + (1 if len(self.synergies) > 1 else 0)

    @property
    def box(self) -> np.ndarray:
        return np.array([self.bounds_O[0] - self.margin, self.bounds_O[1] + self.margin])

    def random(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, size=(n, self.dim))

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
        if len(self.synergies) > 1:
            k = self.synergies.index(synergy or self.synergies[0])
            g[12] = 2.0 * (k + 0.5) / len(self.synergies) - 1.0
        if np.any(np.abs(g) > 1.0 + 1e-9):
            raise ValueError("pose outside the genome's box")
        return g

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
        L[:3, 3] = p + np.array([g[10] * self.lateral, g[11] * self.lateral, up])
        if len(self.synergies) > 1:
            k = min(int((g[12] + 1.0) / 2.0 * len(self.synergies)), len(self.synergies) - 1)
        else:
            k = 0
        return A, P, L, self.synergies[k]

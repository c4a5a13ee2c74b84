"""Objects whose symmetry a part breaks (the mug's handle, the bleach bottle's spray head): the body alone is
symmetric, so from most views the body's depth fits every turn about its axis equally well and only the part tells
the poses apart. Pose estimation turns each good body fit through the body's symmetry, so that every side of the
part is among the hypotheses, and ranks them by the part's own evidence, pixel by pixel: the part seen where the
pose puts it, or free space (the table, the background) seen through where it would be. A part hidden behind the
body or by something else is neutral: the sides it could be on stay a near tie, and the estimate says so (its gap).

Pixels, not the scorer's cells: a handle is about one cell wide, and a cell's median depth is the background's.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from qdgrasp.objects.geometry import rotation_matrix
from qdgrasp.perception.geometry import ModelGeometry
from qdgrasp.platforms.camera import Frame
from qdgrasp.platforms.depth_noise import depth_sigma


@dataclass(frozen=True)
class Part:
    """A part that breaks the symmetry of its object's body, in the object frame.

    The body maps onto itself by ``turns``-fold rotations about ``axis`` through ``centre`` (0: any angle, sampled
    at ``steps``). The part's surface samples are those farther than ``radius`` from the axis, or beyond ``above``
    along it.
    """

    name: str
    centre: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    turns: int = 0
    steps: int = 12
    radius: float | None = None
    above: float | None = None

    @cached_property
    def body_turns(self) -> np.ndarray:
        """T_O_O' (n,4,4) of the body's symmetry, identity first."""
        n = self.steps if self.turns == 0 else self.turns
        c = np.asarray(self.centre, float)
        T = np.tile(np.eye(4), (n, 1, 1))
        for k in range(n):
            T[k, :3, :3] = rotation_matrix(axis=list(self.axis), angle=2 * np.pi * k / n)
            T[k, :3, 3] = c - T[k, :3, :3] @ c
        return T

    def selects(self, points: np.ndarray) -> np.ndarray:
        """Which object-frame points (N,3) lie on the part."""
        a = np.asarray(self.axis, float) / np.linalg.norm(self.axis)
        rel = points - np.asarray(self.centre, float)
        along = rel @ a
        out = np.zeros(len(points), bool)
        if self.radius is not None:
            out |= np.linalg.norm(rel - along[:, None] * a, axis=1) > self.radius
        if self.above is not None:
            out |= along > self.above
        return out


# measured on the catalogue meshes: the mug's body is a cylinder of radius 46 mm about (-20.5, 17.2) mm; the bleach
# bottle's body below 15 cm maps onto itself turned half a turn about (-19.5, 11.7) mm (2.6 mm mean distance)
PARTS = {
    "mug": Part("handle", centre=(-0.0205, 0.0172, 0.0), turns=0, steps=12, radius=0.051),
    "bleach_cleanser": Part("spray head", centre=(-0.0195, 0.0117, 0.0), turns=2, above=0.15),
}


def part_of(geom: ModelGeometry) -> tuple[Part, np.ndarray] | None:
    """The object's part and the indices of its dense surface samples, or None."""
    part = PARTS.get(geom.model.name)
    return None if part is None else (part, np.flatnonzero(part.selects(geom.points)))


def part_evidence(frame: Frame, T_W_O: np.ndarray, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Per pose (H,4,4): (pixels where the part is seen where the pose puts it − pixels where the camera sees
    farther, through where it would be), each camera-facing part sample (N,3) counted once per pixel. Pixels
    where something is nearer (the body, a distractor) or without depth are neutral."""
    T_C_W = np.linalg.inv(frame.T_W_C)
    T = T_C_W[None] @ np.asarray(T_W_O, float)
    pc = np.einsum("hij,nj->hni", T[:, :3, :3], points) + T[:, None, :3, 3]
    nc = np.einsum("hij,nj->hni", T[:, :3, :3], normals)
    z = pc[..., 2]
    front = ((nc * pc).sum(-1) < 0) & (z > 0.02)
    zs = np.where(front, z, 1.0)
    u = np.floor(frame.K[0, 0] * pc[..., 0] / zs + frame.K[0, 2]).astype(int)
    v = np.floor(frame.K[1, 1] * pc[..., 1] / zs + frame.K[1, 2]).astype(int)
    H, W = frame.shape
    inside = front & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    zo = np.full(z.shape, np.nan)
    zo[inside] = frame.depth[v[inside], u[inside]]
    tau = 0.008 + 3 * depth_sigma(np.nan_to_num(z, nan=1.0))
    seen = inside & np.isfinite(zo)
    vote = np.where(seen & (np.abs(zo - z) <= tau), 1, np.where(seen & (zo > z + tau), -1, 0))
    out = np.zeros(len(T))
    for h in range(len(T)):  # one vote per pixel: the part's samples are denser than the pixels
        pix = v[h] * W + u[h]
        keep = vote[h] != 0
        if keep.any():
            _, first = np.unique(pix[keep], return_index=True)
            out[h] = vote[h][keep][first].sum()
    return out

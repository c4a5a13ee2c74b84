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
from typing import TYPE_CHECKING

import numpy as np

from qdgrasp.objects import ObjectModel
from qdgrasp.objects.catalogue import load_config
from qdgrasp.objects.geometry import rotation_matrix
from qdgrasp.perception.geometry import ModelGeometry
from qdgrasp.platforms.camera import Frame
from qdgrasp.platforms.depth_noise import depth_sigma

if TYPE_CHECKING:
    from qdgrasp.perception.segment import TablePlane


@dataclass(frozen=True)
class Part:
    """A part that breaks the symmetry of its object's body, in the object frame (the ``parts`` entry of its
    object.yaml, objects/schema.py).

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
        return self.turned(2 * np.pi * np.arange(n) / n)

    def turned(self, angles) -> np.ndarray:
        """T_O_O' (n,4,4): the body turned by each of ``angles`` (rad) about its axis."""
        c = np.asarray(self.centre, float)
        T = np.tile(np.eye(4), (len(angles), 1, 1))
        for k, angle in enumerate(angles):
            T[k, :3, :3] = rotation_matrix(axis=list(self.axis), angle=float(angle))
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


def declared_part(model: ObjectModel) -> Part | None:
    """The part the object's catalogue entry declares (``parts`` in its object.yaml), or None."""
    cfg, _ = load_config(model.folder)
    if not cfg.parts:
        return None
    p = cfg.parts[0]
    return Part(p.name, tuple(p.centre), tuple(p.axis), p.turns, p.steps, p.radius, p.above)


def part_of(geom: ModelGeometry) -> tuple[Part, np.ndarray] | None:
    """The object's part and the indices of its dense surface samples, or None."""
    part = declared_part(geom.model)
    return None if part is None else (part, np.flatnonzero(part.selects(geom.points)))


def part_votes(
    frame: Frame, T_W_O: np.ndarray, points: np.ndarray, normals: np.ndarray, table: TablePlane | None = None
) -> tuple:
    """Per pose (H,4,4): the part's net votes (pixels where it is seen where the pose puts it − pixels where the
    camera sees farther, through where it would be; each camera-facing part sample (N,3) counted once per pixel;
    pixels where something is nearer, the body or a distractor, or without depth are neutral), and the pixels the
    part covers in the image there (H,), hidden or not: their ratio is the share of the part confirmed, 0 for a
    part that cannot be seen, whatever hides it. The presence decision reads it (presence.py): a mug whose handle
    is nowhere is more likely a can. With the ``table``, a part sample closer to it than the depth tolerance is not
    confirmed by what is seen there: the table would confirm it (a mug fitted lying on a soup can, seen from above,
    its handle flat on the table, had two thirds of its handle confirmed)."""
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
    confirmed = seen & (np.abs(zo - z) <= tau)
    if table is not None:
        pw = np.einsum("hij,nj->hni", np.asarray(T_W_O, float)[:, :3, :3], points) + np.asarray(T_W_O)[:, None, :3, 3]
        confirmed &= table.height(pw.reshape(-1, 3)).reshape(pw.shape[:2]) > tau
    vote = np.where(confirmed, 1, np.where(seen & (zo > z + tau), -1, 0))
    net, cover = np.zeros(len(T)), np.zeros(len(T))
    for h in range(len(T)):  # one vote per pixel: the part's samples are denser than the pixels
        pix = v[h] * W + u[h]
        cover[h] = len(np.unique(pix[inside[h]]))
        keep = vote[h] != 0
        if keep.any():
            _, first = np.unique(pix[keep], return_index=True)
            net[h] = vote[h][keep][first].sum()
    return net, cover

"""Rendered-depth agreement: splat the model at each hypothesis into a coarse grid over the object's image region
and compare with the observed depth and mask. The same score ranks pose hypotheses and tells the tracker when it
has lost the object (a model-agnostic failure detector).

Per grid cell: *match* (the model is visible there, inside the object's mask, at the observed depth), *conflict*
(the model is visible where the camera sees something else: free space in front of it, or another surface at its
depth outside the mask), *occluded* (the observation lies in front of the model: neutral, a distractor or the
gripper). Score = matches / (mask cells + conflicts), in [0, 1].
"""

from __future__ import annotations

import numpy as np

from qdgrasp.perception.threads import torch
from qdgrasp.platforms.camera import Frame
from qdgrasp.platforms.depth_noise import depth_sigma

MAX_CELLS = 96  # cells along the longer side of the region


class DepthAgreement:
    """Observed depth and mask of one image region, pooled into cells, ready to score many poses at once."""

    def __init__(
        self,
        frame: Frame,
        roi: tuple[int, int, int, int],
        cell_px: int,
        mask: np.ndarray | None = None,
        tolerance: float = 0.008,
    ):
        H, W = frame.shape
        x0, y0, x1, y1 = max(0, roi[0]), max(0, roi[1]), min(W, roi[2]), min(H, roi[3])
        self.cell = max(1, int(cell_px), int(np.ceil(max(x1 - x0, y1 - y0) / MAX_CELLS)))
        c = self.cell
        nx, ny = max(1, (x1 - x0) // c), max(1, (y1 - y0) // c)
        self.origin, self.shape = (x0, y0), (ny, nx)
        z = frame.depth[y0 : y0 + ny * c, x0 : x0 + nx * c].astype(float).reshape(ny, c, nx, c).transpose(0, 2, 1, 3)
        z = z.reshape(ny, nx, c * c)
        valid = np.isfinite(z).mean(axis=-1) >= 0.3
        z = np.where(np.isfinite(z), z, np.nan)
        z[~valid] = 0.0  # cells without enough readings: no median (and no all-NaN warning)
        zo = np.where(valid, np.nanmedian(z, axis=-1), np.nan)
        if mask is None:
            m = valid
        else:
            mm = mask[y0 : y0 + ny * c, x0 : x0 + nx * c].reshape(ny, c, nx, c).transpose(0, 2, 1, 3)
            m = (mm.reshape(ny, nx, c * c).mean(axis=-1) >= 0.5) & valid
        self.z_obs = torch.as_tensor(np.nan_to_num(zo, nan=0.0).ravel(), dtype=torch.float32)
        self.valid = torch.as_tensor(valid.ravel())
        self.mask = torch.as_tensor(m.ravel())
        self.tau = torch.as_tensor(tolerance + 3 * depth_sigma(np.nan_to_num(zo, nan=1.0).ravel()), dtype=torch.float32)
        self.K = frame.K
        self.T_C_W = frame.T_C_W

    @property
    def mask_cells(self) -> int:
        return int(self.mask.sum())

    def __call__(self, T_W_O: np.ndarray, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scores (H,) and visible fractions (H,: the share of the model's image cells not hidden by something)."""
        match, conflict, spill, seen, rendered = self._cells(T_W_O, points, normals)
        score = match / (self.mask_cells + conflict + spill + 1e-9)
        return score, seen / np.maximum(rendered, 1)

    def part_cells(self, T_W_O: np.ndarray, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cells (H,) where a part alone (``points``: its samples), rendered at each pose, matches the observation,
        and cells where it conflicts with it (free space or another surface where it would be seen; its points
        that fall outside the region count too). A part hidden behind the body or a distractor is neutral."""
        match, conflict, spill, _, _ = self._cells(T_W_O, points, normals)
        return match, conflict + spill

    def _cells(self, T_W_O: np.ndarray, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per pose: matching, conflicting, spilled (outside the region), seen and rendered cell counts."""
        T = torch.as_tensor(self.T_C_W @ np.asarray(T_W_O, float), dtype=torch.float32)
        P, N = torch.as_tensor(points, dtype=torch.float32), torch.as_tensor(normals, dtype=torch.float32)
        pc = torch.einsum("hij,nj->hni", T[:, :3, :3], P) + T[:, None, :3, 3]
        nc = torch.einsum("hij,nj->hni", T[:, :3, :3], N)
        z = pc[..., 2]
        front = ((nc * pc).sum(-1) < 0) & (z > 0.02)
        zs = torch.where(front, z, torch.ones_like(z))
        u = self.K[0, 0] * pc[..., 0] / zs + self.K[0, 2]
        v = self.K[1, 1] * pc[..., 1] / zs + self.K[1, 2]
        cx = torch.floor((u - self.origin[0]) / self.cell).long()
        cy = torch.floor((v - self.origin[1]) / self.cell).long()
        ny, nx = self.shape
        C = ny * nx
        keep = front & (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
        hyp = torch.arange(len(T))[:, None].expand_as(cx)
        flat = (hyp * C + cy * nx + cx)[keep]
        zr = torch.full((len(T) * C,), float("inf"), dtype=z.dtype)
        zr.scatter_reduce_(0, flat, z[keep], reduce="amin", include_self=True)
        zr = zr.view(len(T), C)
        rendered = torch.isfinite(zr)
        # the model's points that fell outside the region would be seen elsewhere: count them as conflict cells
        spill = ((front & ~keep).sum(1).double() / torch.clamp(front.sum(1).double(), min=1)) * rendered.sum(1)
        zo, tau, valid, mask = self.z_obs, self.tau, self.valid, self.mask
        occluded = rendered & valid & (zr > zo + tau)
        seen = rendered & ~occluded
        agree = seen & valid & ((zr - zo).abs() <= tau)
        match = agree & mask
        conflict = seen & valid & ~match  # free space in front of the observation, or another surface
        count = [c.sum(1).double().numpy() for c in (match, conflict, seen, rendered)]
        return count[0], count[1], spill.numpy(), count[2], count[3]

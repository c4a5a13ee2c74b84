"""Per-object geometry that pose estimation and tracking precompute once: surface samples with normals, a voxel
nearest-point field for batched ICP, a k-d tree for exact refinement, and the symmetry transforms.

Like pinocchio's Model, a ``ModelGeometry`` is immutable and shared (cached per object); per-frame work lives in the
estimator and tracker.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from qdgrasp.objects import ObjectModel, load_object
from qdgrasp.perception.threads import torch

VOXEL = 0.003  # m, resolution of the nearest-point field
MARGIN = 0.05  # m around the bounds where the field is defined
# nearest samples kept per voxel: thin walls (a mug, a spatula) put both faces among the nearest, and only the
# camera-facing one is a valid correspondence
FIELD_K = 6


@dataclass(frozen=True, eq=False)
class ModelGeometry:
    model: ObjectModel
    points: np.ndarray  # (N,3) dense surface samples, object frame
    normals: np.ndarray  # (N,3) outward normals
    tree: cKDTree
    sparse: np.ndarray  # indices of a coarse subset (rendering hypotheses in bulk, pose distances)
    field_origin: np.ndarray
    field_shape: tuple[int, int, int]
    field: np.ndarray  # (X*Y*Z, FIELD_K) indices of the dense points nearest to each voxel centre
    symmetries: np.ndarray  # (S,4,4) T_O_O' (identity first)
    spacing: float  # mean distance between neighbouring dense samples, m

    @property
    def diameter(self) -> float:
        return self.model.diameter

    @property
    def symmetric(self) -> bool:
        return not self.model.symmetry.trivial

    @cached_property
    def torch_points(self) -> torch.Tensor:
        return torch.as_tensor(self.points)

    @cached_property
    def torch_normals(self) -> torch.Tensor:
        return torch.as_tensor(self.normals)

    @cached_property
    def _torch_field(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        dims = torch.as_tensor(self.field_shape)
        return torch.as_tensor(self.field.astype(np.int64)), torch.as_tensor(self.field_origin), dims

    def nearest_torch(self, p_O: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Indices (..., FIELD_K) of dense points near object-frame points (any leading shape), and an inside flag."""
        field, origin, dims = self._torch_field
        ijk = torch.floor((p_O - origin) / VOXEL).long()
        inside = ((ijk >= 0) & (ijk < dims)).all(dim=-1)
        ijk = torch.minimum(torch.clamp(ijk, min=0), dims - 1)
        flat = (ijk[..., 0] * dims[1] + ijk[..., 1]) * dims[2] + ijk[..., 2]
        return field[flat], inside


def _surface_samples(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    log = logging.getLogger("trimesh")
    level, _ = log.level, log.setLevel(logging.ERROR)  # it warns when it returns fewer samples than asked
    try:
        pts, faces = trimesh.sample.sample_surface_even(mesh, n, seed=seed)
    finally:
        log.setLevel(level)
    if len(pts) < n // 2:  # sample_surface_even rejects too many on tiny meshes
        pts, faces = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts), np.asarray(mesh.face_normals[faces])


@lru_cache(maxsize=32)
def model_geometry(name: str, n_points: int = 6000, n_sparse: int = 2500) -> ModelGeometry:
    """The (cached) geometry of catalogue object ``name``."""
    model = load_object(name)
    points, normals = _surface_samples(model.mesh, n_points, seed=0)
    tree = cKDTree(points)
    sparse = np.random.default_rng(0).choice(len(points), min(n_sparse, len(points)), replace=False)
    lo, hi = model.bounds[0] - MARGIN, model.bounds[1] + MARGIN
    shape = tuple(int(s) for s in np.ceil((hi - lo) / VOXEL).astype(int))
    axes = [lo[i] + VOXEL * (np.arange(shape[i]) + 0.5) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    field = tree.query(centres, k=FIELD_K, workers=-1)[1].astype(np.int32)
    spacing = float(np.sqrt(model.mesh.area / len(points)))
    return ModelGeometry(
        model,
        points,
        normals,
        tree,
        sparse,
        lo,
        shape,
        field,
        model.symmetry.transforms(steps=16 if len(model.symmetry.axes) <= 1 else 6),
        spacing,
    )

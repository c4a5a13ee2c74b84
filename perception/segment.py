"""Segment objects on a table without learned weights: fit the table plane, keep what stands above it, split it into
connected regions at depth discontinuities, and rank the regions by how well their size fits a catalogue model.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from scipy.ndimage import binary_fill_holes
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from qdgrasp.errors import PerceptionError
from qdgrasp.objects import ObjectModel
from qdgrasp.platforms.camera import Frame, backproject, world_image
from qdgrasp.platforms.depth_noise import depth_sigma

MAX_TILT_DEG = 30.0  # the table is roughly horizontal in the world (z up)
OBLIQUE = 0.8  # an oriented bounding box below this share of the axis-aligned one's volume: the mesh is turned


@dataclass(frozen=True)
class TablePlane:
    """The support plane: ``normal . p + offset = 0`` with the normal pointing up."""

    normal: np.ndarray
    offset: float
    inlier_fraction: float

    def height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset


@dataclass
class Segment:
    """One connected region above the table: its pixels, world points and size."""

    mask: np.ndarray
    points: np.ndarray
    height: float  # of the top above the table, m
    footprint: np.ndarray  # (2,) extents in the table plane, largest first, m
    colour: np.ndarray  # mean RGB in [0, 1]
    touches_border: bool

    @property
    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0)

    @property
    def pixels(self) -> int:
        return int(self.mask.sum())

    @cached_property
    def solid(self) -> np.ndarray:
        """The mask with its holes filled: what the object covers in the image. Seen from above, a mug's or a
        bowl's inside lies too low above the table to be segmented, a third of its pixels; scored against the bare
        mask, the model's own inside would count against it (its agreement 0.5 instead of 0.8)."""
        ys, xs = np.nonzero(self.mask)
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        out = np.zeros_like(self.mask)
        out[y0:y1, x0:x1] = binary_fill_holes(self.mask[y0:y1, x0:x1])
        return out


def fit_table(
    frame: Frame,
    iterations: int = 200,
    tolerance: float = 0.006,
    rng: np.random.Generator | None = None,
    cloud: np.ndarray | None = None,
) -> TablePlane:
    """RANSAC for the largest near-horizontal plane, refined by least squares on its inliers. ``cloud``: the
    frame's ``world_image``, when the caller has checked and back-projected the frame already."""
    # the valid pixels, in the row-major order backproject gives them
    pts = backproject(frame.check()) if cloud is None else cloud[np.isfinite(cloud[..., 0])]
    rng = rng or np.random.default_rng(0)
    sample = pts[rng.choice(len(pts), min(len(pts), 6000), replace=False)]
    if len(sample) < 50:
        raise PerceptionError(f"only {len(sample)} valid depth pixels: too few to find the table")
    tri = sample[rng.integers(0, len(sample), (iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.maximum(norm, 1e-12) * np.where(normals[:, 2:] < 0, -1.0, 1.0)
    ok = (norm[:, 0] > 1e-9) & (normals[:, 2] > np.cos(np.radians(MAX_TILT_DEG)))
    normals, offsets = normals[ok], -np.einsum("ij,ij->i", normals[ok], tri[ok, 0])
    counts = (np.abs(sample @ normals.T + offsets) < tolerance).sum(axis=0)
    if len(counts) == 0 or counts.max() < 0.1 * len(sample):
        raise PerceptionError("no table plane in view (no horizontal plane covers 10% of the depth image)")
    k = int(np.argmax(counts))
    best, best_count = (normals[k], float(offsets[k])), int(counts[k])
    n, d = best
    inliers = sample[np.abs(sample @ n + d) < tolerance]
    centre = inliers.mean(axis=0)
    n = np.linalg.eigh(np.cov((inliers - centre).T))[1][:, 0]  # the direction of least spread
    n = n * np.sign(n[2])
    return TablePlane(n, -float(n @ centre), best_count / len(sample))


def segment_regions(
    frame: Frame,
    table: TablePlane,
    min_height: float = 0.007,
    min_pixels: int = 60,
    depth_edge: float = 0.012,
    merge_distance: float = 0.015,
    cloud: np.ndarray | None = None,
) -> tuple[list[Segment], list[list[Segment]]]:
    """Connected regions standing above ``table`` (the robot's pixels, ``Frame.robot``, left out), split where depth
    jumps, then regions closer than ``merge_distance`` in 3-D joined again (a mug's rim and its inside are one
    object), largest first; and, for each region made of several such parts, the parts: two objects that touch are
    one region, and the right object is then a part or a union of parts. ``cloud``: the frame's ``world_image``, when
    the caller has checked and back-projected the frame already."""
    if cloud is None:
        cloud = world_image(frame.check())
    H, W = frame.shape
    z = frame.depth.astype(float)
    valid = np.isfinite(z) & (z > 0)
    v, u = np.nonzero(valid)
    height = np.full((H, W), -np.inf)
    height[v, u] = table.height(cloud[v, u])
    sigma = np.where(valid, depth_sigma(np.nan_to_num(z)), 0.0)
    above = valid & (height > np.maximum(min_height, 3 * sigma))
    if frame.robot is not None:  # the robot's own pixels (a self-filter's marks) are no object
        above &= ~np.asarray(frame.robot, bool)
    pieces = _components(above, np.where(valid, z, 0.0), depth_edge + 3 * sigma)
    labels = _merge_close(pieces, cloud, merge_distance, min_pixels=10)
    rgb = frame.rgb.astype(float) / 255.0 if frame.rgb is not None else None

    def segment(mask: np.ndarray) -> Segment:
        p = cloud[mask]
        ys, xs = np.nonzero(mask)
        return Segment(
            mask=mask,
            points=p,
            height=float(np.percentile(height[mask], 98)),
            footprint=_footprint(p, table.normal),
            colour=rgb[mask].mean(axis=0) if rgb is not None else np.full(3, np.nan),
            touches_border=bool(xs.min() == 0 or ys.min() == 0 or xs.max() == W - 1 or ys.max() == H - 1),
        )

    segments, parts = [], []
    ids, counts = np.unique(labels[labels > 0], return_counts=True)
    for i in ids[np.argsort(-counts)]:
        mask = labels == i
        if mask.sum() < min_pixels:
            break
        inside, sizes = np.unique(pieces[mask], return_counts=True)
        if len(inside) > 1:
            parts.append([segment(pieces == k) for k in inside[sizes >= min_pixels]])
        segments.append(segment(mask))
    return segments, parts


def _components(mask: np.ndarray, z: np.ndarray, jump: np.ndarray) -> np.ndarray:
    """Labels (0 = background) of 4-connected pixels of ``mask`` whose depths differ by less than ``jump``."""
    H, W = mask.shape
    index = np.arange(H * W).reshape(H, W)
    right = mask[:, :-1] & mask[:, 1:] & (np.abs(np.diff(z, axis=1)) <= jump[:, 1:])
    down = mask[:-1, :] & mask[1:, :] & (np.abs(np.diff(z, axis=0)) <= jump[1:, :])
    a = np.concatenate([index[:, :-1][right], index[:-1, :][down]])
    b = np.concatenate([index[:, 1:][right], index[1:, :][down]])
    graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(H * W, H * W))
    _, comp = connected_components(graph, directed=False)
    labels = np.where(mask.ravel(), comp + 1, 0).reshape(H, W)
    return labels


def _merge_close(labels: np.ndarray, pts: np.ndarray, distance: float, min_pixels: int) -> np.ndarray:
    """Relabel so that components whose 3-D points come within ``distance`` share one label."""
    ids, counts = np.unique(labels[labels > 0], return_counts=True)
    ids = ids[counts >= min_pixels]
    rng = np.random.default_rng(0)
    trees, clouds = [], []
    for i in ids:
        p = pts[labels == i]
        p = p[rng.choice(len(p), min(len(p), 1500), replace=False)]
        clouds.append(p)
        trees.append(cKDTree(p))
    parent = list(range(len(ids)))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a in range(len(ids)):
        lo_a, hi_a = clouds[a].min(axis=0) - distance, clouds[a].max(axis=0) + distance
        for b in range(a + 1, len(ids)):
            if np.any(clouds[b].max(axis=0) < lo_a) or np.any(clouds[b].min(axis=0) > hi_a):
                continue
            if root(a) != root(b) and np.isfinite(trees[a].query(clouds[b], distance_upper_bound=distance)[0]).any():
                parent[root(b)] = root(a)
    out = np.zeros_like(labels)
    for k, i in enumerate(ids):
        out[labels == i] = ids[root(k)]
    return out


def join(a: Segment, b: Segment, table: TablePlane) -> Segment:
    """One segment of two (an object that depth discontinuities cut in parts)."""
    pts = np.concatenate([a.points, b.points])
    n_a, n_b = len(a.points), len(b.points)
    return Segment(
        mask=a.mask | b.mask,
        points=pts,
        height=max(a.height, b.height),
        footprint=_footprint(pts, table.normal),
        colour=(a.colour * n_a + b.colour * n_b) / (n_a + n_b),
        touches_border=a.touches_border or b.touches_border,
    )


def gap(a: Segment, b: Segment, sample: int = 800) -> float:
    """Smallest 3-D distance between two segments' points (on a subsample), m."""
    rng = np.random.default_rng(0)
    pa = a.points[rng.choice(len(a.points), min(sample, len(a.points)), replace=False)]
    pb = b.points[rng.choice(len(b.points), min(sample, len(b.points)), replace=False)]
    return float(cKDTree(pa).query(pb)[0].min())


def _footprint(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Extents (2-98 percentile) along the principal axes of the points projected on the table plane."""
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    xy = points @ np.stack([e1, np.cross(up, e1)], axis=1)
    xy = xy - xy.mean(axis=0)
    axes = np.linalg.eigh(np.cov(xy.T) + 1e-12 * np.eye(2))[1]
    proj = xy @ axes
    ext = np.percentile(proj, 98, axis=0) - np.percentile(proj, 2, axis=0)
    return np.sort(ext)[::-1]


@lru_cache(maxsize=64)
def _shape_extents(model: ObjectModel) -> tuple[float, float, float]:
    box = model.mesh.bounding_box_oriented.primitive.extents
    tighter = np.prod(box) < OBLIQUE * np.prod(model.extents)
    return tuple(float(x) for x in (box if tighter else model.extents))


def shape_extents(model: ObjectModel) -> np.ndarray:
    """The sides of the model's own box: its mesh's axis-aligned extents, or the oriented bounding box's where that
    is much tighter (a mesh turned in its frame: the Rubik's cube's 76 x 76 x 58 mm axis-aligned box is a 58 mm
    cube's, and compared with it an orange would fit a cube's size)."""
    return np.array(_shape_extents(model))


def size_fit(segment: Segment, model: ObjectModel, use_colour: bool = True) -> float:
    """How well the region's size (and colour) fits ``model`` resting on the table, in (0, 1].

    The model may rest on any of its box faces; the visible footprint can be smaller than the model's (a partial
    view) but not larger, and the height must match one of the model's extents.
    """
    e = shape_extents(model)
    best = np.inf
    for up in range(3):
        side = np.sort(np.delete(e, up))[::-1]
        cost = 2.0 * abs(segment.height - e[up]) / e[up]
        cost += 4.0 * np.sum(np.maximum(0.0, segment.footprint - 1.15 * side - 0.01) / side)
        cost += 0.5 * np.sum(np.maximum(0.0, side - segment.footprint) / side) / 2
        best = min(best, cost)
    if use_colour and np.all(np.isfinite(segment.colour)):
        best += 0.5 * float(np.linalg.norm(segment.colour - np.asarray(model.rgba[:3])))
    return float(np.exp(-best))

"""Geometry of an object: closed volume, mass properties, convex parts and their OBJ files, symmetry groups.

Pure functions over numpy arrays and trimesh meshes, so the loader, the URDF writer and the decomposition tool share
one implementation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

MAX_HULL_VERTICES = 384  # a single-hull collision model keeps at most this many (GJK support is O(n)): <= 0.5 mm off


@dataclass(frozen=True, eq=False)
class ConvexPart:
    """One convex piece of a collision model: vertices (n, 3) in metres, outward-wound triangles (k, 3)."""

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def volume(self) -> float:
        return float(trimesh.Trimesh(self.vertices, self.faces, process=False).volume)


def closed_volume(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, str]:
    """A closed, outward-wound version of ``mesh`` to integrate mass properties over, and how it was obtained.

    Scanned meshes often carry a few slivers (a duplicated face, a 'fin' sharing an edge with two others) that break
    watertightness while the surface is otherwise closed. Those are dropped and the holes refilled, accepted only if
    the surface area barely changed. Otherwise (a real opening) the convex hull is used: right for convex shapes, an
    over-estimate of the spread of mass for concave ones.
    """
    if mesh.is_volume:
        return mesh, "mesh"
    m = mesh.copy()
    m.merge_vertices()
    m.update_faces(m.unique_faces())
    m.update_faces(m.nondegenerate_faces())
    m.remove_unreferenced_vertices()
    for _ in range(3):
        if m.is_watertight:
            break
        edges = m.edges_sorted
        _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
        open_edges = (counts[inverse.ravel()] == 1).reshape(-1, 3).sum(axis=1)
        m.update_faces(open_edges < 2)  # ears and fins: triangles hanging on by one edge
        m.remove_unreferenced_vertices()
        trimesh.repair.fill_holes(m)
    trimesh.repair.fix_normals(m)
    if m.is_volume and abs(m.area - mesh.area) <= 1e-3 * mesh.area:  # slivers only: a real hole is not guessed at
        return m, "repaired mesh"
    return mesh.convex_hull, "convex hull (mesh not closed)"


def mass_properties(volume_mesh: trimesh.Trimesh, mass: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume (m^3), centre of mass and inertia about it (object axes) of a uniform solid of total ``mass``."""
    props = trimesh.triangles.mass_properties(volume_mesh.triangles, density=1.0)  # not the mesh's own density
    volume = float(props.volume)
    inertia = np.asarray(props.inertia, float) * (mass / volume)
    return volume, np.asarray(props.center_mass, float), 0.5 * (inertia + inertia.T)


def diameter(points: np.ndarray) -> float:
    """Largest distance between two points (attained on the hull; chunked to bound memory)."""
    hull = points[ConvexHull(points).vertices]
    best = 0.0
    for i in range(0, len(hull), 1024):
        best = max(best, float(cdist(hull[i : i + 1024], hull).max()))
    return best


def convex_part(points: np.ndarray, max_vertices: int | None = None, tolerance: float = 2e-4) -> ConvexPart:
    """The convex hull of ``points`` as a ConvexPart, optionally thinned to ``max_vertices``.

    Thinning keeps the six axis-extreme points (so the bounding box is exact), then repeatedly adds the vertices that
    lie farthest outside the current hull, until none is more than ``tolerance`` outside or ``max_vertices`` are kept.
    """
    points = np.asarray(points, float)
    try:
        hull = ConvexHull(points)
    except QhullError as exc:
        raise ValueError("the points are flat or too few to bound a volume") from exc
    vertices = points[hull.vertices]
    if max_vertices is not None and len(vertices) > max_vertices:
        keep = list(dict.fromkeys([*np.argmin(vertices, axis=0), *np.argmax(vertices, axis=0)]))
        while len(keep) < max_vertices:
            eq = ConvexHull(vertices[keep]).equations
            signed = vertices @ eq[:, :3].T + eq[:, 3]
            outside, facet = signed.max(axis=1), signed.argmax(axis=1)
            # the farthest point beyond each facet (as quickhull does), worst first: spread over the surface
            order = np.lexsort((-outside, facet))
            first = order[np.r_[True, facet[order][1:] != facet[order][:-1]]]
            worst = first[np.argsort(-outside[first])]
            worst = worst[outside[worst] > tolerance][: max_vertices - len(keep)]
            if len(worst) == 0:
                break
            keep += worst.tolist()
        vertices = vertices[keep]
    hull = ConvexHull(vertices)
    remap = np.full(len(vertices), -1)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    vertices, faces = vertices[hull.vertices], remap[hull.simplices]
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", normals, hull.equations[:, :3]) < 0
    faces[flip] = faces[flip][:, ::-1]
    return ConvexPart(vertices, faces)


def read_parts(path: Path) -> list[np.ndarray]:
    """Vertex sets of the objects (``o`` groups) of an OBJ file; only ``v`` lines and group starts matter."""
    vertices: list[list[float]] = []
    groups: list[list[int]] = []
    for line in Path(path).read_text().splitlines():
        tokens = line.split()
        if not tokens:
            continue
        if tokens[0] in ("o", "g"):
            groups.append([])
        elif tokens[0] == "v":
            if not groups:
                groups.append([])
            vertices.append([float(t) for t in tokens[1:4]])
            groups[-1].append(len(vertices) - 1)
    v = np.asarray(vertices, float)
    return [v[g] for g in groups if g]


def write_obj(path: Path, parts: list[tuple[np.ndarray, np.ndarray]], header: str = "", normals: bool = False) -> None:
    """Write (vertices, faces) pairs as the ``o`` groups of one OBJ (µm resolution); with per-vertex normals."""
    lines = [f"# {row}" for row in header.splitlines()]
    offset = 1
    for i, (v, f) in enumerate(parts):
        lines.append(f"o part_{i}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
        if normals:
            n = trimesh.Trimesh(v, f, process=False).vertex_normals
            lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in n]
            lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in np.asarray(f) + offset]
        else:
            lines += [f"f {a} {b} {c}" for a, b, c in np.asarray(f) + offset]
        offset += len(v)
    Path(path).write_text("\n".join(lines) + "\n")


def rotation_matrix(rpy: list[float] | None = None, axis: list[float] | None = None, angle: float = 0.0) -> np.ndarray:
    """3x3 rotation from fixed-axis roll-pitch-yaw (URDF convention) or from axis-angle."""
    if rpy is not None:
        return Rotation.from_euler("xyz", rpy).as_matrix()
    a = np.asarray(axis, float)
    return Rotation.from_rotvec(a / np.linalg.norm(a) * angle).as_matrix()


def close_group(generators: list[np.ndarray], limit: int = 120, tol: float = 1e-6) -> np.ndarray:
    """The finite rotation group generated by ``generators`` (identity first), as (n, 3, 3)."""
    group = [np.eye(3)]
    frontier = list(generators)
    while frontier:
        g = frontier.pop()
        if any(np.abs(g - h).max() < tol for h in group):
            continue
        group.append(g)
        if len(group) > limit:
            raise ValueError(f"the rotations generate more than {limit} elements (use a continuous axis instead)")
        frontier += [g @ h for h in generators] + [h @ g for h in generators]
    return np.stack(group)

"""A second, independent scene generator: Open3D's CPU ray casting (``open3d.t.geometry.RaycastingScene``, no
OpenGL) instead of pybullet's renderer, so the benchmark measures perception on scenes it was not tuned on.

What differs from ``scenes.py`` on purpose: objects in every stable resting pose (trimesh's ``compute_stable_poses``,
drawn uniformly among the poses of probability >= 3 %, not only upright), cameras anywhere 0.4-1.2 m away at
10-90 degrees of elevation and aimed off the target (targets cut by the image border), other intrinsics, distractors
that include plain boxes, cylinders and spheres, a robot link (a long cylinder) partly in front of the target, its
own Lambertian shading and its own D435-like depth noise (axial noise, flying pixels dropped at depth edges,
speckle holes, 1 mm steps). No physics: stable poses rest exactly on the table.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import trimesh

from qdgrasp.objects import catalogue, load_object
from qdgrasp.platforms.camera import Frame
from qdgrasp.skills.bench import open3d
from qdgrasp.skills.bench.scenes import Scene, look_at

WIDTH, HEIGHT = 640, 480
K = np.array([[605.0, 0.0, 318.2], [0.0, 604.1, 243.7], [0.0, 0.0, 1.0]])
AREA_X, AREA_Y = (-0.2, 0.2), (-0.25, 0.25)  # the table top around the target, m
TABLE = (1.4, 1.0, 0.04)  # m; its top at z = 0, the floor 0.75 m below
MIN_STABLE = 0.03
MIN_VISIBLE_PX, VIEW_TRIES = 100, 30


def mount(elevation_deg: float) -> str:
    return "top" if elevation_deg >= 60 else "45deg" if elevation_deg >= 30 else "side"


@lru_cache(maxsize=32)
def stable_poses(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(T (n,4,4), probability (n,)) of the object's stable resting poses on z = 0, likeliest first."""
    T, p = trimesh.poses.compute_stable_poses(load_object(name).mesh, n_samples=1, threshold=0.0)
    keep = p >= MIN_STABLE
    return np.asarray(T)[keep], np.asarray(p)[keep]


@dataclass
class Body:
    mesh: trimesh.Trimesh  # in the world
    albedo: np.ndarray


@dataclass
class RaycastScene(Scene):
    stable_index: int = 0
    upright: bool = True
    bodies: dict[str, Body] = field(default_factory=dict)


def _primitive(rng: np.random.Generator) -> trimesh.Trimesh:
    kind = rng.integers(3)
    if kind == 0:
        m = trimesh.creation.box(rng.uniform(0.03, 0.15, 3))
    elif kind == 1:
        m = trimesh.creation.cylinder(radius=rng.uniform(0.02, 0.06), height=rng.uniform(0.04, 0.2))
    else:
        m = trimesh.creation.icosphere(subdivisions=2, radius=rng.uniform(0.02, 0.05))
    m.apply_translation([0.0, 0.0, -m.bounds[0, 2]])
    return m


class RaycastMaker:
    """Scenes drawn one after another; ``make(i)`` for the i-th catalogue object (cycling)."""

    def __init__(self, seed: int = 0, objects: list[str] | None = None):
        self.rng = np.random.default_rng(seed)
        self.objects = objects or catalogue()
        table = trimesh.creation.box(TABLE)
        table.apply_translation([0.0, 0.0, -TABLE[2] / 2])
        floor = trimesh.creation.box((6.0, 6.0, 0.02))
        floor.apply_translation([0.0, 0.0, -0.76])
        self.fixed = {"table": Body(table, np.array([0.62, 0.45, 0.3])), "floor": Body(floor, np.array([0.4] * 3))}

    def close(self) -> None:
        pass

    def make(self, index: int, distractors: int | None = None) -> RaycastScene:
        rng = self.rng
        target = self.objects[index % len(self.objects)]
        T_rest, _ = stable_poses(target)
        k = int(rng.integers(len(T_rest)))
        T = _yawed(T_rest[k], rng.uniform(-np.pi, np.pi), np.zeros(2))
        bodies = {"target": Body(_posed(target, T), _albedo(target, rng))}
        placed = [(np.zeros(2), _radius(bodies["target"].mesh))]
        n = int(rng.integers(0, 5)) if distractors is None else distractors
        names = []
        for j in range(n):
            if rng.random() < 0.6:
                name = str(rng.choice([o for o in catalogue() if o != target]))
                Ts, _ = stable_poses(name)
                mesh = _posed(name, Ts[int(rng.integers(len(Ts)))])
                albedo = _albedo(name, rng)
            else:
                name, mesh, albedo = "primitive", _primitive(rng), rng.uniform(0.1, 0.9, 3)
            r = _radius(mesh)
            for _ in range(50):
                xy = np.array([rng.uniform(*AREA_X), rng.uniform(*AREA_Y)])
                if all(np.linalg.norm(xy - p) > r + q + 0.02 for p, q in placed):
                    break
            else:
                continue
            centre = mesh.bounds.mean(axis=0)
            mesh.apply_transform(_yawed(np.eye(4), rng.uniform(-np.pi, np.pi), xy, centre))
            placed.append((xy, r))
            bodies[f"d{j}"] = Body(mesh, albedo)
            names.append(name)
        centre = bodies["target"].mesh.bounds.mean(axis=0)
        diameter = float(np.linalg.norm(np.ptp(bodies["target"].mesh.bounds, axis=0)))
        for _ in range(VIEW_TRIES):
            elevation = rng.uniform(10.0, 90.0)
            azimuth = rng.uniform(-np.pi, np.pi)
            distance = rng.uniform(0.4, 1.2)
            e = np.radians(min(elevation, 89.0))
            eye = centre + distance * np.array([np.cos(e) * np.cos(azimuth), np.cos(e) * np.sin(azimuth), np.sin(e)])
            aim = centre + (rng.normal(0, 0.6 * diameter, 3) if rng.random() < 0.25 else 0.0)  # cut by the border
            T_W_C = look_at(eye, aim)
            scene_bodies = dict(bodies)
            if rng.random() < 0.25:  # a robot link partly in front of the target
                scene_bodies["link"] = Body(_link(eye, centre, diameter, rng), np.array([0.85, 0.85, 0.85]))
            frame = self.render(scene_bodies, T_W_C)
            if np.count_nonzero(frame.segmentation == 0) >= MIN_VISIBLE_PX:
                break
        scene = RaycastScene(target, T, names, mount(elevation), distance, frame, 0, T_W_C)
        scene.stable_index, scene.bodies = k, scene_bodies
        scene.upright = bool((T[:3, :3] @ [0.0, 0.0, 1.0])[2] > np.cos(np.radians(20)))
        return scene

    def absent(self, scene: RaycastScene, how: str) -> Frame | None:
        """A frame without the target: ``removed`` (the same camera, the target taken away), ``out_of_view`` (the
        camera turned to the table elsewhere), ``hidden`` (a board between the camera and the target)."""
        bodies = dict(scene.bodies)
        if how == "removed":
            bodies.pop("target")
            return self.render(bodies, scene.T_W_C)
        eye = scene.T_W_C[:3, 3]
        if how == "hidden":
            c = scene.bodies["target"].mesh.bounds.mean(axis=0)
            d = float(np.linalg.norm(np.ptp(scene.bodies["target"].mesh.bounds, axis=0)))
            board = trimesh.creation.box((2.2 * d, 2.2 * d, 0.01))
            board.apply_transform(look_at(c + 0.5 * (eye - c), c))  # its thin side along the line of sight
            bodies["board"] = Body(board, np.array([0.3, 0.5, 0.3]))
            frame = self.render(bodies, scene.T_W_C)
            return frame if np.count_nonzero(frame.segmentation == 0) == 0 else None
        for _ in range(VIEW_TRIES):
            aim = np.array([self.rng.uniform(-0.6, 0.6), self.rng.uniform(-0.45, 0.45), 0.0])
            frame = self.render(bodies, look_at(eye, aim))
            if np.count_nonzero(frame.segmentation == 0) == 0:
                return frame
        return None

    def render(self, bodies: dict[str, Body], T_W_C: np.ndarray) -> Frame:
        o3d = open3d()
        rc = o3d.t.geometry.RaycastingScene()
        order = [*bodies, *self.fixed]
        everything = {**bodies, **self.fixed}
        for key in order:
            m = everything[key].mesh
            rc.add_triangles(
                o3d.core.Tensor(np.asarray(m.vertices, np.float32)), o3d.core.Tensor(np.asarray(m.faces, np.uint32))
            )
        u, v = np.meshgrid(np.arange(WIDTH) + 0.5, np.arange(HEIGHT) + 0.5)
        d_C = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)  # z = 1
        d_W = d_C @ T_W_C[:3, :3].T
        rays = np.concatenate([np.broadcast_to(T_W_C[:3, 3], d_W.shape), d_W], axis=-1).astype(np.float32)
        hit = rc.cast_rays(o3d.core.Tensor(rays))
        depth = hit["t_hit"].numpy().astype(np.float64)  # along z: the directions have z = 1 in the camera
        gid = hit["geometry_ids"].numpy().astype(np.int64)
        normal = hit["primitive_normals"].numpy()
        ok = np.isfinite(depth)
        gid[~ok] = -1
        albedo = np.array([everything[k].albedo for k in order] + [[0.0, 0.0, 0.0]])
        light = np.array([0.3, -0.4, 0.87])
        shade = 0.35 + 0.65 * np.abs(normal @ light)
        rgb = albedo[gid] * shade[..., None] * self.rng.uniform(0.85, 1.15)
        rgb = np.clip(rgb + self.rng.normal(0, 0.02, rgb.shape), 0, 1)
        depth = _noise(np.where(ok, depth, np.nan), self.rng)
        ids = np.array([_body_id(k, n) for n, k in enumerate(order)] + [-1])
        seg = ids[gid]
        return Frame((rgb * 255).astype(np.uint8), depth.astype(np.float32), K.copy(), T_W_C, segmentation=seg)


def _noise(z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """D435-like: axial sigma 2.5e-3 z^2 plus a per-frame offset, flying pixels at depth edges dropped, speckle."""
    out = z * (1.0 + rng.normal(0, 0.001)) + rng.normal(0, 1, z.shape) * 2.5e-3 * np.nan_to_num(z, nan=1.0) ** 2
    filled = np.nan_to_num(z, nan=10.0)
    edge = np.zeros(z.shape, bool)
    for ax in (0, 1):
        jump = np.abs(np.diff(filled, axis=ax)) > 0.02 * filled.take(range(filled.shape[ax] - 1), axis=ax)
        lo = [slice(None)] * 2
        lo[ax] = slice(0, -1)
        hi = [slice(None)] * 2
        hi[ax] = slice(1, None)
        edge[tuple(lo)] |= jump & (rng.random(jump.shape) < 0.5)
        edge[tuple(hi)] |= jump & (rng.random(jump.shape) < 0.5)
    out[edge | (rng.random(z.shape) < 0.004)] = np.nan
    return np.round(out * 1000.0) / 1000.0


def _body_id(key: str, n: int) -> int:
    """Segmentation ids that do not change when a body is taken away: the target 0, distractor dN N + 1, the rest
    from 100 on; -1 where a ray hits nothing."""
    return 0 if key == "target" else int(key[1:]) + 1 if key[0] == "d" and key[1:].isdigit() else 100 + n


def _posed(name: str, T: np.ndarray) -> trimesh.Trimesh:
    m = load_object(name).mesh.copy()
    m.apply_transform(T)
    return m


def _yawed(T: np.ndarray, yaw: float, xy: np.ndarray, about: np.ndarray | None = None) -> np.ndarray:
    """T turned by ``yaw`` about the vertical through ``about`` (default the origin) and moved by ``xy``."""
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.eye(4)
    R[:2, :2] = [[c, -s], [s, c]]
    p = np.zeros(3) if about is None else np.array([about[0], about[1], 0.0])
    R[:3, 3] = p - R[:3, :3] @ p + [xy[0], xy[1], 0.0]
    return R @ T


def _radius(mesh: trimesh.Trimesh) -> float:
    return 0.5 * float(np.hypot(*np.ptp(mesh.bounds[:, :2], axis=0)))


def _albedo(name: str, rng: np.random.Generator) -> np.ndarray:
    return np.clip(np.asarray(load_object(name).rgba[:3]) * rng.uniform(0.8, 1.1, 3), 0, 1)


def _link(eye: np.ndarray, centre: np.ndarray, diameter: float, rng: np.random.Generator) -> trimesh.Trimesh:
    """A 6 cm robot link across the line of sight, a third of the way to the target, offset to cover part of it."""
    link = trimesh.creation.cylinder(radius=0.03, height=0.6)
    T = look_at(centre + 0.35 * (eye - centre), centre)
    side = T[:3, 0] * rng.uniform(-0.5, 0.5) * diameter
    # the cylinder's axis (z) along the camera's y: vertical in the image
    R = np.eye(4)
    R[:3, :3] = T[:3, :3] @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    R[:3, 3] = T[:3, 3] + side
    link.apply_transform(R)
    return link

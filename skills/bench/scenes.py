"""Synthetic RGB-D scenes for perception: catalogue objects resting on the table at random poses, distractors,
cameras at the paper's mounts (top, 45 degrees, side) 0.4-1.2 m from the target, D435-like depth noise. Objects stand
as their meshes do (``stances="upright"``, the paper's scenes) or, with ``stances="any"``, on any of their stable
faces (objects/faces.py), drawn uniformly, half of the time: a mug on its side, a box on its edge.

A camera pose from which the target cannot be seen at all (the robot or a distractor in the way) is drawn again:
the scenes measure pose estimation. ``SceneMaker.absent`` makes the scenes where "not in view" is the right answer:
the same camera after the target is taken away (only the distractors, or an empty table), and the camera turned
so that the target is outside its field of view (``"out_of_view"``); asking for another catalogue object than the
one in the scene (its place taken by a different object) needs no new frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qdgrasp.objects import catalogue, load_object, rest_pose
from qdgrasp.objects.faces import stable_faces
from qdgrasp.platforms import Platform
from qdgrasp.platforms.camera import Frame
from qdgrasp.sim.camera import render
from qdgrasp.sim.world import World

MOUNTS = {"top": (75.0, 88.0), "45deg": (35.0, 55.0), "side": (12.0, 22.0)}  # camera elevation ranges, degrees
DISTANCE = (0.4, 1.2)
AREA_X, AREA_Y = (0.35, 0.75), (-0.3, 0.3)
STANCES = ("upright", "any")
GAP = 0.03  # m between objects' footprints
MIN_VISIBLE_PX, VIEW_TRIES = 100, 20  # the target must show at least this many pixels; camera poses drawn at most


@dataclass
class Scene:
    target: str
    T_W_O: np.ndarray  # ground truth after settling
    distractors: list[str]
    mount: str
    distance: float
    frame: Frame
    target_body: int
    T_W_C: np.ndarray | None = None
    upright: bool = True  # the target's own z axis within 20 degrees of the world's


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Optical frame (z forward, x right, y down) at ``eye`` looking at ``target`` with the world z up."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


class SceneMaker:
    """Builds scenes one after another in one world (objects are added and removed, the world is reused)."""

    def __init__(
        self, platform: Platform, camera: str, seed: int = 0, objects: list[str] | None = None, stances: str = "upright"
    ):
        if stances not in STANCES:
            raise ValueError(f"SceneMaker: stances must be one of {', '.join(STANCES)}; found {stances!r}")
        self.stances = stances
        self.world = World(platform, seed=seed)
        self.world.reset_robot(platform.configuration("home"))
        self.camera = platform.config.cameras[camera]
        self.rng = np.random.default_rng(seed)
        self.objects = objects or catalogue()
        self._keys: list[str] = []

    def close(self) -> None:
        self.world.close()

    def make(self, index: int, distractors: int | None = None, mount: str | None = None) -> Scene:
        w, rng = self.world, self.rng
        for key in self._keys:
            w.remove_object(key)
        self._keys = []
        target = self.objects[index % len(self.objects)]
        n = int(rng.integers(0, 5)) if distractors is None else distractors
        others = list(rng.choice([o for o in catalogue() if o != target], n, replace=False)) if n else []
        placed: list[tuple[np.ndarray, float]] = []
        bodies, names = {}, []
        for k, name in enumerate([target, *others]):
            obj = load_object(name)
            radius = 0.5 * float(np.hypot(*np.sort(obj.extents)[1:]))
            for _ in range(50):
                xy = np.array([rng.uniform(*AREA_X), rng.uniform(*AREA_Y)])
                if all(np.linalg.norm(xy - p) > radius + r + GAP for p, r in placed):
                    break
            else:
                continue  # no room: fewer distractors
            placed.append((xy, radius))
            key = f"o{k}"
            yaw = rng.uniform(-np.pi, np.pi)
            face = None
            if self.stances == "any" and rng.random() < 0.5:
                face = int(rng.integers(len(stable_faces(name))))
            bodies[key] = w.add_object(name, rest_pose(obj, xy=tuple(xy), yaw=yaw, face=face), key=key)
            self._keys.append(key)
            names.append(str(name))
        w.step(120)  # settle
        T = w.object_pose("o0")
        mount = mount or list(MOUNTS)[index % len(MOUNTS)]
        centre = T[:3, :3] @ load_object(target).mesh.bounding_box.centroid + T[:3, 3]
        for _ in range(VIEW_TRIES):
            elevation = np.radians(rng.uniform(*MOUNTS[mount]))
            azimuth = rng.uniform(-np.pi, np.pi)
            distance = rng.uniform(*DISTANCE)
            eye = centre + distance * np.array(
                [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
            )
            frame = render(w.client, self.camera, T_W_C=look_at(eye, centre), noise="d435", rng=rng)
            if np.count_nonzero(frame.segmentation == bodies["o0"]) >= MIN_VISIBLE_PX:
                break
        upright = bool((T[:3, :3] @ [0.0, 0.0, 1.0])[2] > np.cos(np.radians(20)))
        return Scene(target, T, names[1:], mount, distance, frame, bodies["o0"], frame.T_W_C, upright)

    def absent(self, scene: Scene, how: str) -> Frame | None:
        """A frame of ``scene`` in which its target is not seen: ``"removed"`` (the same camera after the target is
        taken off the table) or ``"out_of_view"`` (the camera turned away from it, towards the table around it);
        None if no such view was found. Call before the next ``make``: ``"removed"`` takes the target away."""
        w, rng = self.world, self.rng
        if how == "removed":
            w.remove_object("o0")
            self._keys.remove("o0")
            return render(w.client, self.camera, T_W_C=scene.T_W_C, noise="d435", rng=rng)
        if how != "out_of_view":
            raise ValueError(f"SceneMaker.absent: how must be 'removed' or 'out_of_view'; found {how!r}")
        eye = scene.T_W_C[:3, 3]
        for _ in range(VIEW_TRIES):
            aim = np.array([rng.uniform(0.1, 1.0), rng.uniform(-0.6, 0.6), 0.0])  # somewhere on the table
            frame = render(w.client, self.camera, T_W_C=look_at(eye, aim), noise="d435", rng=rng)
            if np.count_nonzero(frame.segmentation == scene.target_body) == 0:
                return frame
        return None

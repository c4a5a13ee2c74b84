"""Which pixels of a frame show the robot itself: a robot self-filter.

Each of the robot's collision shapes is posed by forward kinematics at the measured joint state (the gripper's
fingers included), taken as its convex hull inflated by a padding, and every pixel whose world point falls inside one
is marked (``Frame.robot``); segmentation then leaves those pixels out. Without it a link is a region like any other:
on an empty table the FR3's base fits a power drill and a bowl, the SIH hand at home a power drill, and closed fingers
make a region at the TCP. The shapes are ROS's ``robot_self_filter``'s (padded convex shapes, one test per point); the
poses are the collision checker's own (one forward kinematics for collision and masking).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import coal
import numpy as np
from scipy.spatial import ConvexHull

from qdgrasp.errors import ConfigError
from qdgrasp.platforms.camera import Frame, pixels_to_world, project
from qdgrasp.platforms.collision import CollisionChecker
from qdgrasp.platforms.depth_noise import depth_sigma
from qdgrasp.platforms.driver import RobotState

PADDING = 0.01  # m: hand-eye calibration, joint encoder and depth errors, and the visual mesh outside the collision one
ROUND = 32  # sides of the polygon that stands for a cylinder's or a sphere's round


@dataclass(frozen=True)
class _Hull:
    """A convex shape in its own frame: inside where ``planes[:, :3] @ p + planes[:, 3] <= 0`` (unit normals)."""

    planes: np.ndarray
    corners: np.ndarray


def _outline(shape) -> np.ndarray:
    """Points whose convex hull contains ``shape`` (in its frame)."""
    grow = 1.0 / np.cos(np.pi / ROUND)  # a polygon around the circle, not inside it
    if isinstance(shape, coal.Box):
        return np.array(np.meshgrid(*([-1.0, 1.0],) * 3)).reshape(3, -1).T * shape.halfSide
    if isinstance(shape, coal.Cylinder):
        angle = np.linspace(0.0, 2.0 * np.pi, ROUND, endpoint=False)
        ring = np.stack([np.cos(angle), np.sin(angle)], axis=1) * shape.radius * grow
        return np.concatenate([np.c_[ring, np.full(ROUND, z)] for z in (-shape.halfLength, shape.halfLength)])
    if isinstance(shape, coal.Sphere):
        k = np.arange(8 * ROUND) + 0.5  # a Fibonacci sphere, grown more than the ring for its sparser points
        polar, azimuth = np.arccos(1 - 2 * k / len(k)), np.pi * (1 + 5**0.5) * k
        unit = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1)
        return unit * shape.radius * grow**2
    if isinstance(shape, coal.BVHModelBase):
        return np.asarray(shape.vertices(), float)
    if isinstance(shape, coal.ConvexBase):
        return np.asarray(shape.points(), float)
    raise ConfigError(f"the self-filter knows no {type(shape).__name__} shape (box, cylinder, sphere or mesh)")


def _hull(points: np.ndarray) -> _Hull:
    hull = ConvexHull(points)
    return _Hull(planes=hull.equations, corners=points[hull.vertices])


class RobotSelfFilter:
    """Marks the robot's pixels in frames of ``platform``'s cameras (``mask``, ``apply``); ``padding`` (m) inflates
    every shape, plus three depth-noise sigmas at the pixel's depth."""

    def __init__(self, platform, padding: float = PADDING):
        self.checker = CollisionChecker(platform)  # its robot geometry and forward kinematics; no environment
        robot = self.checker.geom.geometryObjects[: self.checker.n_robot_geoms]
        self.hulls: list[_Hull] = []
        for g in robot:
            try:
                self.hulls.append(_hull(_outline(g.geometry)))
            except ConfigError as exc:
                raise ConfigError(f"{platform.name}: geometry '{g.name}': {exc}") from None
        self.padding = float(padding)

    def mask(self, frame: Frame, q: np.ndarray, gripper: dict[str, float] | None = None) -> np.ndarray:
        """(H, W) bool: the pixels of ``frame`` whose world point lies inside the robot at arm configuration ``q``
        and actuated finger joints ``gripper`` (None: as last given, at first the default synergy's pre-shape)."""
        if gripper:
            self.checker.set_gripper(gripper)
        poses = self.checker.robot_placements(q)
        H, W = frame.shape
        depth = np.asarray(frame.depth, float)
        out = np.zeros((H, W), bool)
        for T, hull in zip(poses, self.hulls, strict=True):
            corners = hull.corners @ T[:3, :3].T + T[:3, 3]
            uv, z = project(corners, frame.K, frame.T_W_C)
            if z.max() <= 0.0:
                continue  # behind the camera
            if z.min() > 0.05:  # the pixels the shape's corners span, grown by the padding it may take
                grow = frame.K[0, 0] * (self.padding + 3.0 * float(depth_sigma(z.max()))) / z.min() + 1.0
                (u0, v0), (u1, v1) = np.floor(uv.min(axis=0) - grow), np.ceil(uv.max(axis=0) + grow)
                u0, v0, u1, v1 = int(max(u0, 0)), int(max(v0, 0)), int(min(u1, W)), int(min(v1, H))
            else:  # around the camera: every pixel may see it
                u0, v0, u1, v1 = 0, 0, W, H
            if u0 >= u1 or v0 >= v1:
                continue
            zs = depth[v0:v1, u0:u1]
            v, u = np.nonzero(np.isfinite(zs) & (zs > 0) & ~out[v0:v1, u0:u1])
            zs = zs[v, u]
            local = (pixels_to_world(u + u0, v + v0, zs, frame.K, frame.T_W_C) - T[:3, 3]) @ T[:3, :3]
            pad = self.padding + 3.0 * depth_sigma(zs)
            inside = (local @ hull.planes[:, :3].T + hull.planes[:, 3]).max(axis=1) <= pad
            out[v[inside] + v0, u[inside] + u0] = True
        return out

    def apply(self, frame: Frame, state: RobotState) -> Frame:
        """``frame`` with its robot pixels marked (``Frame.robot``) from ``state``, measured when it was taken."""
        return dataclasses.replace(frame, robot=self.mask(frame, state.q, state.gripper))

"""A flat textured plate carried by a robot link or lying in the world: what a calibration board screwed to the
flange, or one lying on the table, looks like to the simulated cameras. Visual only (a static body with no collision
shape, moved onto the link before each frame): it changes neither the planning scene nor the arm's dynamics.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb

from qdgrasp.sim.world import World, pose_to_pb


def _quad_obj(width: float, height: float) -> str:
    """A width x height quad centred on its frame, facing +z; seen from +z with +y up, its texture reads upright."""
    w, h = width / 2, height / 2
    return (
        f"v {-w} {-h} 0\nv {w} {-h} 0\nv {w} {h} 0\nv {-w} {h} 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
        "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n"
    )


class Plate:
    """A plate showing ``image`` (H,W[,3] uint8), ``size`` (width, height) metres, at ``T_link_plate`` on ``link``
    (``link`` None: fixed in the world at ``T_link_plate``).

    Seen from the plate's +z side with its +y up, the image reads upright (never mirrored). Call ``follow()``
    before rendering: it puts the plate where the link is now.
    """

    def __init__(self, world: World, image: np.ndarray, size: tuple[float, float], link: str | None, T_link_plate):
        self.world, self.link = world, link
        self.T_link_plate = np.asarray(T_link_plate, float)
        folder = Path(tempfile.mkdtemp(prefix="qdgrasp_plate_"))
        (folder / "plate.obj").write_text(_quad_obj(*size))
        rgb = image if image.ndim == 3 else np.repeat(image[..., None], 3, axis=2)
        cv2.imwrite(str(folder / "plate.png"), np.ascontiguousarray(rgb[..., ::-1]))
        c = world.client
        visual = pb.createVisualShape(pb.GEOM_MESH, fileName=str(folder / "plate.obj"), physicsClientId=c)
        self.body = pb.createMultiBody(0, -1, visual, physicsClientId=c)
        texture = pb.loadTexture(str(folder / "plate.png"), physicsClientId=c)
        pb.changeVisualShape(self.body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=c)
        self.follow()

    def follow(self) -> np.ndarray:
        """Move the plate onto the link's current pose; returns the plate's pose in the world."""
        T = self.T_link_plate if self.link is None else self.world.link_pose(self.link) @ self.T_link_plate
        pb.resetBasePositionAndOrientation(self.body, *pose_to_pb(T), physicsClientId=self.world.client)
        return T


def extent_along_z(world: World, links, T_W_F: np.ndarray) -> float:
    """How far ``links`` reach along frame F's z axis now (their bounding boxes' corners, in F): where a plate
    carried in front of a hand must be to stay clear of its fingers."""
    inv = np.linalg.inv(T_W_F)
    far = -np.inf
    for link in links:
        lo, hi = pb.getAABB(world.robot, world.link_index[link], physicsClientId=world.client)
        corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        far = max(far, float(np.max((inv @ corners.T)[2])))
    return far

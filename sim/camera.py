"""Simulated RGB-D cameras: pybullet's CPU renderer behind the platform's pinhole intrinsics and extrinsic ``T_W_C``,
with the camera's RealSense-like depth noise (``qdgrasp.platforms.depth_noise``), so that perception is tested on
frames that look like a D435's.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from qdgrasp.platforms.camera import Frame, decimated_intrinsics, decimated_size
from qdgrasp.platforms.config import Camera
from qdgrasp.platforms.depth_noise import add_depth_noise

NEAR, FAR = 0.05, 4.0
OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])  # optical (z fwd, y down) -> OpenGL camera (z back, y up)


#: where pybullet's rasteriser puts the principal point, against the projection's (cx, cy), in Frame's convention
#: (pixel u spans [u, u + 1)); measured by tests/test_render_intrinsics.py
RASTER_OFFSET = (0.5, -0.5)


def intrinsic_matrix(cam: Camera) -> np.ndarray:
    return np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])


def as_configured(cam: Camera) -> Camera:
    """The camera to render so that the image's principal point is the configured (cx, cy): for frames whose
    receiver knows only the configuration (a camera driver's images on LCM carry no intrinsics)."""
    return cam.model_copy(update={"cx": cam.cx - RASTER_OFFSET[0], "cy": cam.cy - RASTER_OFFSET[1]})


def decimated_camera(cam: Camera, k: int) -> Camera:
    """``cam`` rendering only every ``k``-th pixel: ``render`` of it gives ``render(cam).decimated(k)``'s rays (the
    kept pixels' centres) at a fraction of the rasteriser's cost."""
    K = intrinsic_matrix(cam)
    K[:2, 2] += RASTER_OFFSET
    K = decimated_intrinsics(K, k)
    if k == 1:
        return cam
    w, h = decimated_size(cam.width, cam.height, k)
    cx, cy = K[:2, 2] - RASTER_OFFSET
    return cam.model_copy(update={"width": w, "height": h, "fx": K[0, 0], "fy": K[1, 1], "cx": cx, "cy": cy})


def projection_matrix(cam: Camera, near: float = NEAR, far: float = FAR) -> list[float]:
    """OpenGL projection equivalent to the pinhole intrinsics (column-major, as pybullet wants)."""
    W, H = cam.width, cam.height
    P = np.array(
        [
            [2 * cam.fx / W, 0.0, 1.0 - 2 * cam.cx / W, 0.0],
            [0.0, 2 * cam.fy / H, 2 * cam.cy / H - 1.0, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return P.T.flatten().tolist()


def view_matrix(T_W_C: np.ndarray) -> list[float]:
    return np.linalg.inv(T_W_C @ OPTICAL_TO_GL).T.flatten().tolist()


def render(
    client: int,
    cam: Camera,
    T_W_C: np.ndarray | None = None,
    noise: str | None = None,
    rng: np.random.Generator | None = None,
    stamp: float = 0.0,
    decimate: int = 1,
) -> Frame:
    """Render a frame from ``cam`` at ``T_W_C`` (default: a world-fixed camera's configured pose; a wrist camera's
    is its link's pose at capture, ``cam.pose(world.link_pose)``) with the camera's noise model; ``decimate``: only
    every so many pixels (``decimated_camera``)."""
    cam = decimated_camera(cam, decimate)
    T = cam.pose() if T_W_C is None else np.asarray(T_W_C, float)
    _, _, rgba, zbuf, seg = pb.getCameraImage(
        cam.width,
        cam.height,
        view_matrix(T),
        projection_matrix(cam),
        renderer=pb.ER_TINY_RENDERER,
        flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)[..., :3].copy()
    zbuf = np.asarray(zbuf, dtype=np.float64).reshape(cam.height, cam.width)
    depth = FAR * NEAR / (FAR - (FAR - NEAR) * zbuf)
    seg = np.asarray(seg, dtype=np.int64).reshape(cam.height, cam.width)
    body = np.where(seg >= 0, seg & 0xFFFFFF, -1)
    depth[zbuf >= 1.0 - 1e-7] = np.nan
    kind = cam.depth_noise if noise is None else noise
    if kind != "none":
        depth = add_depth_noise(depth, cam.fx, cam.fy, kind, rng or np.random.default_rng(0))
    K = intrinsic_matrix(cam)
    K[:2, 2] += RASTER_OFFSET  # the principal point the rendered image really has (pixel u spans [u, u + 1))
    return Frame(rgb, depth.astype(np.float32), K, T, stamp, segmentation=body)


class SimCamera:
    """One of the platform's cameras in a ``World``, as a frame source (the same interface as a RealSense)."""

    def __init__(self, world, name: str, noise: str | None = None):
        self.world, self.name, self.noise = world, name, noise
        world.render(name, noise="none")  # fail now, naming the cameras, if there is no such camera

    def read(self, timeout: float | None = None, decimate: int = 1) -> Frame:
        """A frame rendered now (never waits: ``timeout`` is for sources that do), stamped with the simulation time;
        ``decimate``: rendered at that fraction of the resolution."""
        return self.world.render(self.name, noise=self.noise, decimate=decimate)

    def now(self) -> float:
        """The clock of this camera's stamps: the simulation's time."""
        return self.world.time

    def close(self) -> None:
        pass

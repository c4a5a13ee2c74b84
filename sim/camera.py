"""Simulated RGB-D cameras: pinhole intrinsics + extrinsic ``T_W_C``, pybullet's CPU renderer, and a RealSense-like
depth noise model, so that perception is tested on frames that look like a D435's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb

from qdgrasp.platforms.config import Camera

NEAR, FAR = 0.05, 4.0
NOISE_K = {"none": 0.0, "d435": 3.6e-3, "d455": 1.9e-3}  # axial sigma = k z^2 (facts §6)
OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])  # optical (z fwd, y down) -> OpenGL camera (z back, y up)


@dataclass
class Frame:
    """One RGB-D frame: colour (H,W,3 uint8), depth in metres (H,W float32, NaN where invalid), per-pixel body ids."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    K: np.ndarray
    T_W_C: np.ndarray
    stamp: float = 0.0


def intrinsic_matrix(cam: Camera) -> np.ndarray:
    return np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])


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
) -> Frame:
    """Render a frame from ``cam`` (at ``T_W_C``, default the calibrated pose) with the camera's noise model."""
    T = cam.T_W_C.matrix() if T_W_C is None else np.asarray(T_W_C, float)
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
        depth = add_depth_noise(depth, cam, kind, rng or np.random.default_rng(0))
    K = intrinsic_matrix(cam)
    # pybullet's rasteriser samples at pixel corners, not centres (measured against known surfaces): report the
    # principal point the rendered image really has, in the usual pixel-centre convention
    K[0, 2] += 0.5
    K[1, 2] -= 0.5
    return Frame(rgb, depth.astype(np.float32), body, K, T, stamp)


def add_depth_noise(depth: np.ndarray, cam: Camera, kind: str, rng: np.random.Generator) -> np.ndarray:
    """D4xx-like depth: axial noise k z^2, a small scale bias, 1 mm quantisation, dropouts at grazing incidence.

    Returns a new array; NaN marks pixels without a depth reading, as the RealSense SDK's zero does.
    """
    z = depth.copy()
    valid = np.isfinite(z)
    sigma = NOISE_K[kind] * z**2
    z[valid] = z[valid] * (1.0 - 0.0019) + rng.normal(0.0, 1.0, valid.sum()) * sigma[valid]  # ~981 mm at 1 m
    z = np.round(z * 1000.0) / 1000.0
    # incidence from the depth gradient: steep surfaces return no depth (and so do a few random pixels)
    gy, gx = np.gradient(np.where(valid, depth, np.nanmax(depth) if valid.any() else FAR))
    zx, zy = gx * cam.fx / np.maximum(depth, 1e-6), gy * cam.fy / np.maximum(depth, 1e-6)
    cos_incidence = 1.0 / np.sqrt(1.0 + zx**2 + zy**2)
    drop = (cos_incidence < 0.15) | (rng.random(z.shape) < 0.002)
    z[drop | ~valid] = np.nan
    return z


def backproject(frame: Frame, mask: np.ndarray | None = None) -> np.ndarray:
    """World points (N,3) of the valid depth pixels (optionally inside ``mask``)."""
    v, u = np.nonzero(np.isfinite(frame.depth) & (True if mask is None else mask))
    z = frame.depth[v, u].astype(float)
    K = frame.K
    pts_c = np.stack([(u + 0.5 - K[0, 2]) * z / K[0, 0], (v + 0.5 - K[1, 2]) * z / K[1, 1], z], axis=1)
    return pts_c @ frame.T_W_C[:3, :3].T + frame.T_W_C[:3, 3]

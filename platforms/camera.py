"""The camera data model: an RGB-D ``Frame``, projection and back-projection, what a frame source yields.

It sits with the platform, which declares its cameras (``config.Camera``), below the two that use it: perception
reads frames, the simulated cameras (``qdgrasp.sim.camera``) make them. Neither imports the other.

Pixel-centre convention: pixel (u, v) covers [u, u+1) x [v, v+1) and its centre is (u + 0.5, v + 0.5). Depth is metres
along the optical axis (z forward, x right, y down), NaN where the sensor has no reading. ``T_W_C`` is the optical
frame in the world (hand-eye calibration), so every output of perception is in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from qdgrasp.errors import PerceptionError


@dataclass
class Frame:
    """One RGB-D frame: colour (H,W,3 uint8), depth (H,W float32 metres, NaN invalid), intrinsics K, extrinsic T_W_C
    (for a wrist camera: its pose at capture), ``stamp`` the capture time (s; see ``FrameSource`` for the clock).

    ``segmentation`` (per-pixel body ids) exists only for simulated frames; perception never reads it, tests and
    benchmarks use it as ground truth. ``robot`` (H,W bool): the pixels that show the robot itself, marked by a
    self-filter (``qdgrasp.perception.self_filter``) from the joint state; None where nobody marked them.
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    T_W_C: np.ndarray
    stamp: float = 0.0
    segmentation: np.ndarray | None = None
    robot: np.ndarray | None = None

    @property
    def T_C_W(self) -> np.ndarray:
        """The world in the camera's optical frame: the inverse of ``T_W_C``, for world-to-image steps."""
        R, t = np.asarray(self.T_W_C, float)[:3, :3], np.asarray(self.T_W_C, float)[:3, 3]
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R.T, -R.T @ t
        return T

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape  # type: ignore[return-value]

    def decimated(self, k: int) -> Frame:
        """Every ``k``-th pixel of each row and column (pixel (k u, k v) becomes (u, v)), with its intrinsics: a
        smaller frame for work that needs speed more than detail (a live track). Depth is sampled, not averaged, so
        no pixel mixes an edge's two surfaces."""
        K = decimated_intrinsics(self.K, k)
        if k == 1:
            return self
        seg = None if self.segmentation is None else self.segmentation[::k, ::k]
        robot = None if self.robot is None else self.robot[::k, ::k]
        return Frame(self.rgb[::k, ::k], self.depth[::k, ::k], K, self.T_W_C, self.stamp, seg, robot)

    def check(self) -> Frame:
        """Raise a PerceptionError naming what is wrong with the frame; return it unchanged when it is usable."""
        d = np.asarray(self.depth)
        if d.ndim != 2 or d.size == 0:
            raise PerceptionError(f"depth must be a non-empty (H, W) image; found shape {d.shape}")
        if not np.issubdtype(d.dtype, np.floating):
            raise PerceptionError(f"depth must be float metres (NaN for no reading); found dtype {d.dtype}")
        if self.rgb is not None and np.asarray(self.rgb).shape[:2] != d.shape:
            raise PerceptionError(f"rgb {np.asarray(self.rgb).shape} and depth {d.shape} differ in size")
        if self.robot is not None and np.shape(self.robot) != d.shape:
            raise PerceptionError(f"the robot mask {np.shape(self.robot)} and depth {d.shape} differ in size")
        K = np.asarray(self.K, float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise PerceptionError(f"intrinsics K must be a 3x3 matrix with positive focal lengths; found {K.tolist()}")
        T = np.asarray(self.T_W_C, float)
        rigid = (
            T.shape == (4, 4) and np.all(np.isfinite(T)) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4)
        )
        if not rigid:
            raise PerceptionError("T_W_C must be a finite 4x4 rigid transform (camera optical frame in the world)")
        valid = np.isfinite(d) & (d > 0)
        if not valid.any():
            raise PerceptionError("the depth image has no valid pixel (all NaN or zero): is the camera streaming?")
        return self


class FrameSource(Protocol):
    """Anything that yields frames: a simulated camera (``qdgrasp.sim.camera.SimCamera``), a RealSense
    (``qdgrasp.perception.realsense.RealSenseCamera``), or your own driver.

    ``read`` waits at most ``timeout`` s (None: the source's own limit) and raises ``CameraLostError`` when no
    frame comes; each frame's ``stamp`` is its capture time, in wall-clock seconds unless the source has a ``now()``
    giving its clock (a simulation's time). ``qdgrasp.perception.freshness`` judges the frames' age. ``decimate``
    asks for every ``decimate``-th pixel (``Frame.decimated``); a source that can capture the smaller image directly
    (a simulated camera renders it) does, which is where the time goes."""

    def read(self, timeout: float | None = None, decimate: int = 1) -> Frame: ...

    def close(self) -> None: ...


def decimated_intrinsics(K: np.ndarray, k: int) -> np.ndarray:
    """The intrinsics of every ``k``-th pixel of an image with intrinsics ``K``: the same rays through the kept
    pixels' centres (pixel k u's centre, k u + 0.5, is the new pixel u's, u + 0.5)."""
    if int(k) != k or k < 1:
        raise ValueError(f"decimation must be a whole number >= 1; found {k}")
    out = np.array(K, float)
    out[:2, :2] /= k
    out[:2, 2] = (out[:2, 2] - 0.5) / k + 0.5
    return out


def decimated_size(width: int, height: int, k: int) -> tuple[int, int]:
    """(width, height) of every ``k``-th pixel of a width x height image."""
    return -(-width // k), -(-height // k)


def world_image(frame: Frame) -> np.ndarray:
    """Every pixel's world point (H,W,3), NaN where there is no depth: the frame back-projected once, for every step
    of a detection to share."""
    H, W = frame.depth.shape
    out = np.full((H, W, 3), np.nan)
    valid = np.isfinite(frame.depth) & (frame.depth > 0)
    v, u = np.nonzero(valid)
    out[v, u] = pixels_to_world(u, v, frame.depth[v, u].astype(float), frame.K, frame.T_W_C)
    return out


def backproject(frame: Frame, mask: np.ndarray | None = None) -> np.ndarray:
    """World points (N,3) of the valid depth pixels (optionally inside ``mask``), in row-major pixel order."""
    valid = np.isfinite(frame.depth) & (frame.depth > 0)
    v, u = np.nonzero(valid if mask is None else valid & mask)
    return pixels_to_world(u, v, frame.depth[v, u].astype(float), frame.K, frame.T_W_C)


def pixels_to_world(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray, T_W_C: np.ndarray) -> np.ndarray:
    pts = np.stack([(u + 0.5 - K[0, 2]) * z / K[0, 0], (v + 0.5 - K[1, 2]) * z / K[1, 1], z], axis=-1)
    return pts @ T_W_C[:3, :3].T + T_W_C[:3, 3]


def project(points_W: np.ndarray, K: np.ndarray, T_W_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous pixel coordinates (N,2) and depths (N,) of world points (depth <= 0: behind the camera)."""
    T_C_W = np.linalg.inv(T_W_C)
    pc = points_W @ T_C_W[:3, :3].T + T_C_W[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([K[0, 0] * pc[:, 0] / z + K[0, 2], K[1, 1] * pc[:, 1] / z + K[1, 2]], axis=1)
    return uv, z

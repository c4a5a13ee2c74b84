"""An Intel RealSense D4xx as a frame source (optional: ``pip install "qdgrasp[realsense]"``).

Depth is aligned to the colour stream and converted to metres (NaN where the SDK reports 0); the intrinsics come
from the stream profile; ``T_W_C`` is your hand-eye calibration of the colour optical frame.
"""

from __future__ import annotations

import time

import numpy as np

from qdgrasp.errors import CameraLostError, PerceptionError
from qdgrasp.platforms.camera import Frame


class RealSenseCamera:
    def __init__(
        self, T_W_C: np.ndarray, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30
    ):
        try:
            import pyrealsense2 as rs
        except ImportError as exc:
            raise PerceptionError('a RealSense camera needs pyrealsense2: pip install "qdgrasp[realsense]"') from exc
        self.rs, self.T_W_C = rs, np.asarray(T_W_C, float)
        config = rs.config()
        if serial:
            config.enable_device(serial)
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        config.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        self.pipeline = rs.pipeline()
        try:
            profile = self.pipeline.start(config)
        except RuntimeError as exc:
            raise PerceptionError(f"cannot start the RealSense{f' {serial}' if serial else ''}: {exc}") from exc
        self.scale = profile.get_device().first_depth_sensor().get_depth_scale()
        self.align = rs.align(rs.stream.color)
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        # the SDK's principal point is in the pixel-corner convention that Frame uses (pixel u spans [u, u+1))
        self.K = np.array([[intr.fx, 0.0, intr.ppx + 0.5], [0.0, intr.fy, intr.ppy + 0.5], [0.0, 0.0, 1.0]])

    def read(self, timeout: float | None = None, decimate: int = 1) -> Frame:
        """The next frame within ``timeout`` s (default 1 s), stamped on arrival (wall clock), every
        ``decimate``-th pixel."""
        timeout_ms = max(1, round(1000 * (1.0 if timeout is None else timeout)))
        try:
            frames = self.align.process(self.pipeline.wait_for_frames(timeout_ms))
        except RuntimeError as exc:
            raise CameraLostError(f"RealSense: no frame within {timeout_ms} ms ({exc})") from exc
        depth = np.asanyarray(frames.get_depth_frame().get_data()).astype(np.float32) * self.scale
        depth[depth <= 0] = np.nan
        rgb = np.asanyarray(frames.get_color_frame().get_data()).copy()
        return Frame(rgb, depth, self.K, self.T_W_C, stamp=time.time()).decimated(decimate)

    def close(self) -> None:
        self.pipeline.stop()

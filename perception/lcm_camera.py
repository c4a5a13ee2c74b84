"""A camera in another process as a frame source: drake ``lcmt_image_array`` messages on LCM (what the sim-server's
camera process and drake's RGB-D sensor publishers send; ``platforms.transports.images`` is the codec).

The intrinsics and a world-fixed camera's ``T_W_C`` are the platform's (``cameras.<name>`` in platform.yaml; the
image messages carry neither). A wrist camera moves with the arm: its pose at each frame's stamp comes on
``pose_channel`` (an ``lcmt_viewer_draw`` with the frame's ``utime``, sent just before the frame, as the sim-server's
camera process does), and a frame whose pose did not come is refused (counted), never placed where the camera was
not. ``read()`` returns the newest frame not returned before, as a camera's next frame: it waits at most
``wait`` s for the first one and ``stale`` s for each next one (or the ``timeout`` given), then raises
``CameraLostError`` (failure code ``camera_lost``): a stalled or dead camera is a clear failure, never a hang, and
never an old picture taken for a new one (tracking over five frames sees five frames). Each frame carries the
sender's capture stamp (wall-clock seconds); ``perception.freshness`` judges its age.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from qdgrasp.errors import CameraLostError, DriverError
from qdgrasp.platforms.camera import Frame
from qdgrasp.platforms.transports.images import channel, decode, decode_poses, pose_channel
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_image_array, lcmt_viewer_draw
from qdgrasp.platforms.transports.network import with_receive_buffer

STALE = 2.0  # s: a frame older than this is a camera that stopped (rates down to 1 Hz under load pass)
WAIT = 20.0  # s for the first frame (a camera process starting beside the simulation)
POSES_KEPT = 16  # a wrist camera's latest poses, by stamp: its frame follows its pose within a few messages


class LcmCamera:
    def __init__(
        self,
        platform,
        camera: str,
        url: str,
        *,
        channel_name: str | None = None,
        stale: float = STALE,
        wait: float = WAIT,
        allow_network: bool = False,
    ):
        cams = platform.config.cameras
        if camera not in cams:
            raise DriverError(f"platform '{platform.name}' has no camera '{camera}'; cameras: {sorted(cams)}")
        cam = cams[camera]
        self.name, self.stale, self.wait = camera, stale, wait
        self.K = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
        self.T_W_C = None if cam.on_link else cam.pose()  # a wrist camera's: each frame's own, from its pose message
        self.size = (cam.height, cam.width)
        self.channel = channel_name or channel(camera)
        self._latest = None  # the newest lcmt_image_array, not decoded yet, and its camera pose
        self._poses: OrderedDict[int, np.ndarray] = OrderedDict()  # utime -> T_W_C, a wrist camera's latest
        self._new = threading.Condition()
        self.received = 0  # frames accepted
        self._returned = 0  # the count of the frame ``read`` returned last
        self.bus = LcmBus(with_receive_buffer(url), allow_network)
        self.bus.subscribe(self.channel, lcmt_image_array, self._on_images)
        if cam.on_link:
            self.pose_channel = pose_channel(camera) if channel_name is None else f"{channel_name}_POSE"
            self.bus.subscribe(self.pose_channel, lcmt_viewer_draw, self._on_pose)
        self.bus.start()

    def _on_pose(self, msg) -> bool:
        """A wrist camera's pose at a frame's stamp (one link named after the camera)."""
        if msg.num_links != 1 or msg.link_name[0] != self.name:
            return False
        T = decode_poses(msg)[self.name]
        if not np.all(np.isfinite(T)):
            return False
        with self._new:
            self._poses[msg.timestamp] = T
            while len(self._poses) > POSES_KEPT:
                self._poses.popitem(last=False)
        return True

    def _on_images(self, msg) -> bool:
        """Keep the newest array that claims this camera's resolution; pixels are decoded only when read (a mission
        reads a few frames of the stream, and decoding every one would take the interpreter from the driver's
        threads during a motion)."""
        if msg.num_images < 2 or any((img.height, img.width) != self.size for img in msg.images[: msg.num_images]):
            return False  # not this camera's resolution: another sender, or a misconfigured one
        with self._new:
            T = self.T_W_C if self.T_W_C is not None else self._poses.get(msg.header.utime)
            if T is None:
                return False  # a wrist camera's frame without its pose: where it was taken is unknown
            self._latest = (msg, T)
            self.received += 1
            self._new.notify_all()
        return True

    def read(self, timeout: float | None = None, decimate: int = 1) -> Frame:
        """The next frame: newer than the last one returned, within ``timeout`` s (default: ``wait`` for the first,
        ``stale`` for each next one; see the module docstring), every ``decimate``-th pixel. Its age is
        ``perception.freshness``'s to judge."""
        while True:
            with self._new:
                first = self._returned == 0
                limit = timeout if timeout is not None else self.wait if first else self.stale
                if not self._new.wait_for(lambda: self.received > self._returned, timeout=limit):
                    if first:
                        raise CameraLostError(
                            f"camera '{self.name}': no image on LCM channel {self.channel} ({self.bus.url}) within "
                            f"{limit:g} s; rejected messages: {dict(self.bus.rejected) or 'none'}"
                        )
                    raise CameraLostError(f"camera '{self.name}': no new image for {limit:g} s (the camera stopped)")
                self._returned, (msg, T_W_C) = self.received, self._latest
            try:
                images = decode(msg)
            except DriverError:  # malformed pixels behind a plausible header: counted, and the next one awaited
                self.bus.rejected[self.channel] += 1
                continue
            return Frame(images.rgb, images.depth, self.K, T_W_C, images.stamp).decimated(decimate)

    def close(self) -> None:
        self.bus.close()

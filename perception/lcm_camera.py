"""A camera in another process as a frame source: drake ``lcmt_image_array`` messages on LCM (what the sim-server's
camera process and drake's RGB-D sensor publishers send; ``platforms.transports.images`` is the codec).

The intrinsics and ``T_W_C`` are the platform's (``cameras.<name>`` in platform.yaml; the image messages carry
neither). ``read()`` returns the newest frame not returned before, as a camera's next frame: it waits at most
``wait`` s for the first one and ``stale`` s for each next one, then raises ``CameraLostError`` (failure code
``camera_lost``): a stalled or dead camera is a clear failure, never a hang, and never an old picture taken for a new
one (tracking over five frames sees five frames).
"""

from __future__ import annotations

import threading

import numpy as np

from qdgrasp.errors import CameraLostError, DriverError
from qdgrasp.platforms.camera import Frame
from qdgrasp.platforms.transports.images import channel, decode
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_image_array
from qdgrasp.platforms.transports.network import with_receive_buffer

STALE = 2.0  # s: a frame older than this is a camera that stopped (rates down to 1 Hz under load pass)
WAIT = 20.0  # s for the first frame (a camera process starting beside the simulation)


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
        self.T_W_C = cam.T_W_C.matrix()
        self.size = (cam.height, cam.width)
        self.channel = channel_name or channel(camera)
        self._latest = None  # the newest lcmt_image_array, not decoded yet
        self._new = threading.Condition()
        self.received = 0  # frames accepted
        self._returned = 0  # the count of the frame ``read`` returned last
        self.bus = LcmBus(with_receive_buffer(url), allow_network)
        self.bus.subscribe(self.channel, lcmt_image_array, self._on_images)
        self.bus.start()

    def _on_images(self, msg) -> bool:
        """Keep the newest array that claims this camera's resolution; pixels are decoded only when read (a mission
        reads a few frames of the stream, and decoding every one would take the interpreter from the driver's
        threads during a motion)."""
        if msg.num_images < 2 or any((img.height, img.width) != self.size for img in msg.images[: msg.num_images]):
            return False  # not this camera's resolution: another sender, or a misconfigured one
        with self._new:
            self._latest = msg
            self.received += 1
            self._new.notify_all()
        return True

    def read(self) -> Frame:
        """The next frame: newer than the last one returned (see the module docstring)."""
        while True:
            with self._new:
                first = self._returned == 0
                if not self._new.wait_for(
                    lambda: self.received > self._returned, timeout=self.wait if first else self.stale
                ):
                    if first:
                        raise CameraLostError(
                            f"camera '{self.name}': no image on LCM channel {self.channel} ({self.bus.url}) within "
                            f"{self.wait:g} s; rejected messages: {dict(self.bus.rejected) or 'none'}"
                        )
                    raise CameraLostError(
                        f"camera '{self.name}': no new image for {self.stale:g} s (the camera stopped)"
                    )
                self._returned, msg = self.received, self._latest
            try:
                images = decode(msg)
            except DriverError:  # malformed pixels behind a plausible header: counted, and the next one awaited
                self.bus.rejected[self.channel] += 1
                continue
            return Frame(images.rgb, images.depth, self.K, self.T_W_C, images.stamp)

    def close(self) -> None:
        self.bus.close()

"""RGB-D frames on LCM in drake's ``lcmt_image_array`` (as drake's RGB-D sensor publishers send them): one array per
camera tick holding a colour image (RGB or RGBA, uint8) and a depth image (``PIXEL_FORMAT_DEPTH``: uint16
millimetres, 0 = no reading, or float32 metres), each optionally zlib-compressed. Object poses for a scene's
viewers travel in drake's ``lcmt_viewer_draw`` (position, quaternion w-x-y-z), as drake's visualizer sends them.

One codec for both ends: the sim-server's camera process encodes, ``perception.lcm_camera`` decodes.
"""

from __future__ import annotations

import threading
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING
from urllib.parse import urlsplit, urlunsplit

import numpy as np

from qdgrasp.errors import DriverError
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_header, lcmt_image, lcmt_image_array, lcmt_viewer_draw

if TYPE_CHECKING:
    from qdgrasp.platforms.platform import Platform

IMG = lcmt_image
MAX_SIDE = 16384  # pixels: anything larger is a malformed message, not an image
_DTYPES = {IMG.CHANNEL_TYPE_UINT8: np.uint8, IMG.CHANNEL_TYPE_UINT16: np.uint16, IMG.CHANNEL_TYPE_FLOAT32: np.float32}
_CHANNELS = {IMG.PIXEL_FORMAT_RGB: 3, IMG.PIXEL_FORMAT_RGBA: 4, IMG.PIXEL_FORMAT_DEPTH: 1}


def channel(camera: str) -> str:
    """The LCM channel of a camera's image arrays (drake names its default ``DRAKE_RGBD_CAMERA_IMAGES``)."""
    return f"QDGRASP_RGBD_{camera.upper()}"


def pose_channel(camera: str) -> str:
    """The LCM channel of a wrist camera's pose at each frame: a ``lcmt_viewer_draw`` of one link named after the
    camera, ``T_W_C`` of its optical frame, stamped with its frame's ``utime`` and sent just before it."""
    return f"{channel(camera)}_POSE"


SCENE_CHANNEL = "QDGRASP_SIM_SCENE"  # lcmt_viewer_draw of the simulated objects (the sim-server publishes it)


def scene_url(platform: Platform) -> str:
    """Where the scene's small messages travel: the arm's LCM URL, else LCM's default group, this host only."""
    arm = platform.config.driver.transports.get("arm")
    if arm is None or arm.kind != "lcm" or not arm.url.startswith("udpm://"):
        return "udpm://239.255.76.67:7667?ttl=0"
    return arm.url


def image_url(platform: Platform) -> str:
    """Where images travel: the scene's LCM group on the next port. Images are hundreds of kB each: on the
    control port every driver and robot-side socket would have to receive and drop them."""
    parts = urlsplit(scene_url(platform))
    return urlunsplit(parts._replace(netloc=f"{parts.hostname}:{(parts.port or 7667) + 1}"))


@dataclass(frozen=True)
class RgbdImages:
    """One decoded array: colour (H,W,3 uint8), depth (H,W float32 metres, NaN = no reading), the sender's
    timestamp (s) and sequence number."""

    rgb: np.ndarray
    depth: np.ndarray
    stamp: float
    seq: int


def _image(data: np.ndarray, name: str, fmt: int, ctype: int, utime: int, seq: int, compress: bool) -> lcmt_image:
    img = lcmt_image()
    img.header = lcmt_header()
    img.header.seq, img.header.utime, img.header.frame_name = seq, utime, name
    img.height, img.width = data.shape[:2]
    raw = np.ascontiguousarray(data).astype(data.dtype.newbyteorder("<"), copy=False).tobytes()
    img.row_stride = len(raw) // img.height
    img.data = zlib.compress(raw, 1) if compress else raw
    img.size = len(img.data)
    img.bigendian = False
    img.pixel_format, img.channel_type = fmt, ctype
    img.compression_method = IMG.COMPRESSION_METHOD_ZLIB if compress else IMG.COMPRESSION_METHOD_NOT_COMPRESSED
    return img


def encode(
    rgb: np.ndarray, depth: np.ndarray, stamp: float, seq: int, frame: str, *, depth_mm: bool = True, compress=True
) -> lcmt_image_array:
    """An image array from colour and depth (metres, NaN = none): depth as uint16 mm (drake's 16U) or float32."""
    utime = round(stamp * 1e6)
    if depth_mm:
        mm = np.where(np.isfinite(depth), np.clip(np.round(depth * 1000.0), 0, 65535), 0).astype(np.uint16)
        d = _image(mm, f"{frame}/depth", IMG.PIXEL_FORMAT_DEPTH, IMG.CHANNEL_TYPE_UINT16, utime, seq, compress)
    else:
        d = _image(
            depth.astype(np.float32),
            f"{frame}/depth",
            IMG.PIXEL_FORMAT_DEPTH,
            IMG.CHANNEL_TYPE_FLOAT32,
            utime,
            seq,
            compress,
        )
    c = _image(
        np.asarray(rgb, np.uint8), f"{frame}/color", IMG.PIXEL_FORMAT_RGB, IMG.CHANNEL_TYPE_UINT8, utime, seq, compress
    )
    msg = lcmt_image_array()
    msg.header = lcmt_header()
    msg.header.seq, msg.header.utime, msg.header.frame_name = seq, utime, frame
    msg.images = [c, d]
    msg.num_images = 2
    return msg


def _pixels(img: lcmt_image) -> np.ndarray:
    if img.pixel_format not in _CHANNELS or img.channel_type not in _DTYPES:
        raise DriverError(
            f"image '{img.header.frame_name}': unsupported pixel format {img.pixel_format} / channel type "
            f"{img.channel_type}"
        )
    if not (0 < img.width <= MAX_SIDE and 0 < img.height <= MAX_SIDE):
        raise DriverError(f"image '{img.header.frame_name}': size {img.width} x {img.height} out of range")
    if img.compression_method == IMG.COMPRESSION_METHOD_ZLIB:
        raw = zlib.decompress(img.data)
    elif img.compression_method == IMG.COMPRESSION_METHOD_NOT_COMPRESSED:
        raw = img.data
    else:
        raise DriverError(
            f"image '{img.header.frame_name}': compression {img.compression_method} not supported (zlib or none)"
        )
    dtype = np.dtype(_DTYPES[img.channel_type]).newbyteorder(">" if img.bigendian else "<")
    channels = _CHANNELS[img.pixel_format]
    row = img.width * channels * dtype.itemsize
    if img.row_stride < row or len(raw) < img.row_stride * img.height:
        raise DriverError(
            f"image '{img.header.frame_name}': {len(raw)} bytes for {img.height} rows of {img.row_stride}"
        )
    rows = np.frombuffer(raw, np.uint8, img.row_stride * img.height).reshape(img.height, img.row_stride)[:, :row]
    return (
        np.ascontiguousarray(rows).view(dtype).reshape(img.height, img.width, channels).astype(dtype.newbyteorder("="))
    )


def decode(msg: lcmt_image_array) -> RgbdImages:
    """Colour and depth from an image array (the first of each kind); DriverError naming what is malformed."""
    rgb = depth = None
    for img in msg.images[: msg.num_images]:
        if img.pixel_format in (IMG.PIXEL_FORMAT_RGB, IMG.PIXEL_FORMAT_RGBA) and rgb is None:
            rgb = _pixels(img)[..., :3].astype(np.uint8)
        elif img.pixel_format == IMG.PIXEL_FORMAT_DEPTH and depth is None:
            px = _pixels(img)[..., 0]
            if img.channel_type == IMG.CHANNEL_TYPE_UINT16:
                depth = np.where(px > 0, px.astype(np.float32) / 1000.0, np.nan).astype(np.float32)
            else:
                depth = np.where(np.isfinite(px) & (px > 0), px, np.nan).astype(np.float32)
    if rgb is None or depth is None:
        raise DriverError(f"image array '{msg.header.frame_name}' lacks a colour or a depth image")
    if rgb.shape[:2] != depth.shape:
        raise DriverError(
            f"image array '{msg.header.frame_name}': colour {rgb.shape[:2]} and depth {depth.shape} differ"
        )
    return RgbdImages(rgb, depth, msg.header.utime / 1e6, msg.header.seq)


def encode_poses(poses: dict[str, np.ndarray], stamp: float) -> lcmt_viewer_draw:
    """Named 4x4 poses as a ``lcmt_viewer_draw`` (quaternions w, x, y, z as drake's)."""
    from scipy.spatial.transform import Rotation

    msg = lcmt_viewer_draw()
    msg.timestamp = round(stamp * 1e6)
    msg.num_links = len(poses)
    msg.link_name = list(poses)
    msg.position = [list(map(float, T[:3, 3])) for T in poses.values()]
    msg.quaternion = [[float(v) for v in np.roll(Rotation.from_matrix(T[:3, :3]).as_quat(), 1)] for T in poses.values()]
    return msg


def decode_poses(msg: lcmt_viewer_draw) -> dict[str, np.ndarray]:
    from scipy.spatial.transform import Rotation

    out = {}
    for name, p, q in zip(msg.link_name, msg.position, msg.quaternion, strict=True):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(np.roll(np.asarray(q, float), -1)).as_matrix()
        T[:3, 3] = p
        out[name] = T
    return out


class SceneListener:
    """The newest ``lcmt_viewer_draw`` on ``SCENE_CHANNEL``: where a simulator says its objects are (ground truth for
    reports and benchmarks of missions run against it; a robot's own skills never read it)."""

    def __init__(self, url: str):
        from qdgrasp.platforms.transports.lcm_bus import LcmBus

        self._poses: dict[str, np.ndarray] | None = None
        self._lock = threading.Lock()
        self.bus = LcmBus(url)
        self.bus.subscribe(SCENE_CHANNEL, lcmt_viewer_draw, self._on_scene)
        self.bus.start()

    def _on_scene(self, msg) -> bool:
        poses = decode_poses(msg)
        with self._lock:
            self._poses = poses
        return True

    def pose(self, name: str) -> np.ndarray | None:
        with self._lock:
            return None if self._poses is None else self._poses.get(name)

    def close(self) -> None:
        self.bus.close()

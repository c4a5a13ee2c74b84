"""Cameras behind the sim-server: drake image arrays on LCM, rendered from the live scene in another process, read
by the LCM frame source; malformed messages refused; a dead camera is a clear failure, not a hang."""

from __future__ import annotations

import os
import signal
import time
import zlib
from pathlib import Path

import lcm
import numpy as np
import pytest

from qdgrasp.errors import CameraLostError, DriverError
from qdgrasp.objects import load_object
from qdgrasp.perception.lcm_camera import LcmCamera
from qdgrasp.platforms.transports.images import channel, decode, encode, image_url
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_image_array
from qdgrasp.sim.process import RT_PRIORITY, SHARED_HOST_STATUS_TIMEOUT, SimServerProcess, private_endpoints

from robot_side import move_through_stalls


def _images(h=24, w=32, seed=0):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.3, 2.0, (h, w)).astype(np.float32)
    depth[0, :3] = np.nan
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8), depth


@pytest.mark.parametrize("depth_mm", [True, False])
@pytest.mark.parametrize("compress", [True, False])
def test_image_arrays_round_trip_in_drakes_encodings(depth_mm, compress):
    rgb, depth = _images()
    msg = lcmt_image_array.decode(encode(rgb, depth, 12.25, 7, "front", depth_mm=depth_mm, compress=compress).encode())
    assert [img.header.frame_name for img in msg.images] == ["front/color", "front/depth"]
    out = decode(msg)
    assert (out.rgb == rgb).all() and out.stamp == 12.25 and out.seq == 7
    assert np.isnan(out.depth[0, :3]).all()
    assert np.nanmax(np.abs(out.depth - depth)) <= (0.0005 if depth_mm else 0.0)


def test_malformed_image_arrays_are_refused_naming_what_is_wrong():
    rgb, depth = _images()

    def broken(change):
        msg = encode(rgb, depth, 1.0, 1, "front")
        change(msg)
        return lcmt_image_array.decode(msg.encode())

    def truncate(m):
        m.images[1].data = zlib.compress(zlib.decompress(m.images[1].data)[:-10])
        m.images[1].size = len(m.images[1].data)

    def huge(m):
        m.images[0].width = 10**6

    def jpeg(m):
        m.images[0].compression_method = 2

    def no_depth(m):
        m.images, m.num_images = m.images[:1], 1

    for change, match in [(truncate, "bytes for"), (huge, "out of range"), (jpeg, "compression"), (no_depth, "lacks")]:
        with pytest.raises(DriverError, match=match):
            decode(broken(change))


@pytest.fixture
def streaming(platform):
    cameras = list(platform.config.cameras)
    arm = platform.config.driver.transports.get("arm")
    if not cameras or arm is None or arm.kind != "lcm":
        pytest.skip(f"platform {platform.name} has no camera or no LCM arm")
    # the robot side is a process on this machine: its statuses are allowed what a sim-server world allows them
    endpoints = private_endpoints(platform).with_endpoints(status_timeout=SHARED_HOST_STATUS_TIMEOUT)
    T = np.eye(4)
    T[:3, 3] = [0.5, -0.1, 0.05]
    server = SimServerProcess(endpoints, objects={"soup_can": T}, cameras=cameras[:1], camera_rate=5).start()
    camera = LcmCamera(endpoints, cameras[0], image_url(endpoints))
    yield endpoints, server, camera
    camera.close()
    server.kill()


def _fresh(camera: LcmCamera, after: float):
    """A frame stamped after ``after``; the camera process may starve on a loaded machine (``camera_lost`` then is
    the source's right answer, tested on its own below), so this waits up to 60 s through it."""
    deadline = time.monotonic() + 60
    lost = None
    while time.monotonic() < deadline:
        try:
            frame = camera.read()
        except CameraLostError as exc:
            lost = exc
            continue
        if frame.stamp > after:
            return frame
        time.sleep(0.05)
    raise AssertionError(f"no fresh frame in 60 s (last: {lost})")


def _world_points(frame):
    v, u = np.nonzero(np.isfinite(frame.depth))
    z = frame.depth[v, u]
    K = frame.K
    P = np.c_[(u + 0.5 - K[0, 2]) * z / K[0, 0], (v + 0.5 - K[1, 2]) * z / K[1, 1], z, np.ones_like(z)]
    return (frame.T_W_C @ P.T).T[:, :3]


def test_the_sim_servers_camera_sees_the_live_scene_through_the_lcm_source(streaming):
    platform, _, camera = streaming
    frame = _fresh(camera, 0.0)
    assert frame.depth.shape == camera.size and frame.rgb.dtype == np.uint8
    P = _world_points(frame)
    on_table = P[(np.abs(P[:, 0] - 0.8) < 0.4) & (np.abs(P[:, 1]) < 0.7) & (P[:, 2] < 0.02)]
    assert len(on_table) > 1000 and abs(np.median(on_table[:, 2])) < 0.005  # the table plane, at its height
    centre = np.array([0.5, -0.1]) + load_object("soup_can").mesh.bounds.mean(axis=0)[:2]  # YCB: off-centre frames
    near_can = P[np.hypot(P[:, 0] - centre[0], P[:, 1] - centre[1]) < 0.045]
    assert len(near_can) > 20 and near_can[:, 2].max() > 0.06  # the can stands there (it is 10 cm tall)

    # the robot moves (through its own driver): the camera shows it where it is now
    driver = platform.driver_class()(platform)
    driver.connect()
    try:
        q = driver.read_state().q
        goal = q + np.r_[0.5, -0.3, np.zeros(platform.n_arm - 2)]
        goal = np.clip(goal, platform.limits.lower + 0.05, platform.limits.upper - 0.05)
        move_through_stalls(driver, goal)
        moved = _fresh(camera, time.time())
    finally:
        driver.close()
    changed = np.abs(np.nan_to_num(moved.depth, nan=9.0) - np.nan_to_num(frame.depth, nan=9.0)) > 0.03
    assert changed.mean() > 0.002, "the arm moved but the image did not change"


def _real_time_allowed() -> bool:
    try:
        os.sched_param(1)
        return os.sched_get_priority_max(os.SCHED_RR) > 0 and os.geteuid() == 0
    except (AttributeError, OSError):
        return False


def test_the_robot_side_runs_at_real_time_priority_and_its_camera_process_does_not(platform):
    cameras = list(platform.config.cameras)
    if not cameras:
        pytest.skip(f"platform {platform.name} has no camera")
    endpoints = private_endpoints(platform)
    server = SimServerProcess(endpoints, cameras=cameras[:1], camera_rate=5, rt_priority=RT_PRIORITY).start()
    try:
        _check_priorities(server)
    finally:
        server.kill()


def _check_priorities(server) -> None:
    pid = server.proc.pid
    threads = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    children = [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    assert children, "the sim-server runs its camera process as a child"
    expected = os.SCHED_RR if _real_time_allowed() else os.SCHED_OTHER  # where allowed
    assert {os.sched_getscheduler(t) for t in threads} == {expected}, "every thread of the robot side, LCM's too"
    assert {os.sched_getscheduler(c) for c in children} == {os.SCHED_OTHER}, "the camera process is a normal one"


def test_a_dead_camera_is_a_camera_lost_failure_within_its_staleness_limit(streaming):
    _, server, camera = streaming
    _fresh(camera, 0.0)
    children = Path(f"/proc/{server.pid}/task/{server.pid}/children").read_text().split()
    assert children, "the sim-server runs its camera process as a child"
    for pid in children:
        os.kill(int(pid), signal.SIGKILL)
    camera.stale = 1.0
    t = time.monotonic()
    with pytest.raises(CameraLostError, match="no new image"):
        for _ in range(5):  # the frames already on their way, then nothing
            camera.read()
    assert time.monotonic() - t < 10.0
    assert server.proc.poll() is None  # the robot side runs on: a camera fault is not a robot fault


def test_the_lcm_source_refuses_malformed_messages_and_waits_a_bounded_time(platform):
    if not platform.config.cameras:
        pytest.skip(f"platform {platform.name} has no camera")
    endpoints = private_endpoints(platform)
    name = next(iter(platform.config.cameras))
    camera = LcmCamera(endpoints, name, image_url(endpoints), wait=0.5)
    try:
        lc = lcm.LCM(image_url(endpoints))
        lc.publish(channel(name), b"not an image array")
        rgb, depth = _images()  # a well-formed array of the wrong resolution for this camera
        lc.publish(channel(name), encode(rgb, depth, 1.0, 1, name).encode())
        t = time.monotonic()
        with pytest.raises(CameraLostError, match="no image"):
            camera.read()
        assert time.monotonic() - t < 5.0
        assert sum(camera.bus.rejected.values()) == 2 and camera.received == 0
    finally:
        camera.close()


def test_the_image_types_have_drakes_fields_in_drakes_order():
    """A changed field, order or type changes the LCM fingerprint: drake's peers would drop every message."""
    from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_header, lcmt_image, lcmt_viewer_draw

    assert lcmt_header.__slots__ == ["seq", "utime", "frame_name"]
    assert lcmt_image.__slots__ == [
        "header",
        "width",
        "height",
        "row_stride",
        "size",
        "data",
        "bigendian",
        "pixel_format",
        "channel_type",
        "compression_method",
    ]
    assert lcmt_image_array.__slots__ == ["header", "num_images", "images"]
    assert lcmt_viewer_draw.__slots__ == ["timestamp", "num_links", "link_name", "position", "quaternion"]
    assert (lcmt_image.PIXEL_FORMAT_DEPTH, lcmt_image.CHANNEL_TYPE_UINT16, lcmt_image.COMPRESSION_METHOD_ZLIB) == (
        5,
        3,
        1,
    )

"""A wrist camera over LCM: the sim-server's camera process sends each frame's camera pose (at the frame's stamp)
just before the frame, and the LCM source places every frame where the camera was; a frame without its pose is
refused, never placed at a guess."""

from __future__ import annotations

import shutil
import time

import lcm
import numpy as np
import pytest

from qdgrasp.errors import CameraLostError
from qdgrasp.perception.lcm_camera import LcmCamera
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.camera import world_image
from qdgrasp.platforms.transports.images import channel, encode, encode_poses, image_url, pose_channel
from qdgrasp.sim.process import SimServerProcess, private_endpoints
from qdgrasp.sim.world import World

from robot_side import move_through_stalls

# a wrist camera beside the hand looking along its approach, for each TCP link the test knows how to mount one on
MOUNTS = {
    "panda_hand": ("panda_hand", "{xyz: [0.06, 0.0, 0.03], rpy: [0.0, 0.0, 1.5708]}"),
    "sih_palm": ("tool0", "{xyz: [0.0, -0.09, 0.03], rpy: [0.02, -0.03, 0.0]}"),
}
H, W = 48, 64  # a small wrist camera: the test is about poses, not pixels


@pytest.fixture
def wrist(platform, tmp_path):
    """The platform with a wrist camera 'wrist' (no depth noise), from a copy of its folder."""
    mount = MOUNTS.get(platform.config.arm.tcp.link)
    if mount is None or not platform.config.cameras:
        pytest.skip(f"no wrist mount known for platform {platform.name}")
    folder = tmp_path / platform.name
    shutil.copytree(platform.folder, folder)
    path = folder / "platform.yaml"
    lines = path.read_text().splitlines(keepends=True)
    at = next(i for i, line in enumerate(lines) if line.startswith("cameras:"))
    entry = f"{{width: {W}, height: {H}, fx: 50.0, fy: 50.0, cx: 32.0, cy: 24.0, depth_noise: none"
    lines.insert(at + 1, f"  wrist: {entry}, link: {mount[0]}, T_L_C: {mount[1]}}}\n")
    path.write_text("".join(lines))
    return load_platform(folder)


def test_a_wrist_frame_is_served_at_its_own_pose_and_refused_without_one(platform, wrist):
    endpoints = private_endpoints(wrist)
    url = image_url(endpoints)
    camera = LcmCamera(endpoints, "wrist", url, wait=0.5)
    lc = lcm.LCM(url)
    rng = np.random.default_rng(0)
    rgb, depth = rng.integers(0, 256, (H, W, 3), dtype=np.uint8), np.full((H, W), 0.5, np.float32)
    try:
        lc.publish(channel("wrist"), encode(rgb, depth, 10.0, 1, "wrist").encode())  # no pose for it
        with pytest.raises(CameraLostError, match="no image"):
            camera.read()
        assert camera.received == 0 and camera.bus.rejected[channel("wrist")] == 1

        T = np.eye(4)
        T[:3, 3] = [0.4, -0.1, 0.6]
        lc.publish(pose_channel("wrist"), encode_poses({"wrist": T}, 11.0).encode())
        lc.publish(pose_channel("wrist"), encode_poses({"other": np.eye(4)}, 11.0).encode())  # another camera's
        lc.publish(channel("wrist"), encode(rgb, depth, 11.0, 2, "wrist").encode())
        frame = camera.read(timeout=20.0)
        assert frame.stamp == 11.0 and np.allclose(frame.T_W_C, T)
        assert camera.bus.rejected[pose_channel("wrist")] == 1
    finally:
        camera.close()


def _expected(wrist, q) -> np.ndarray:
    """The wrist camera's pose at joints ``q``, from this process's own kinematics."""
    with World(wrist) as world:
        world.reset_robot(q)
        return wrist.config.cameras["wrist"].pose(world.link_pose)


def _frame_after(camera: LcmCamera, after: float):
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        frame = camera.read()
        if frame.stamp > after:
            return frame
    raise AssertionError("no frame in 60 s")


def _on_table(frame) -> float:
    """The share of the frame's valid pixels that land on the table plane (z = 0) through the frame's pose."""
    P = world_image(frame).reshape(-1, 3)
    P = P[np.isfinite(P[:, 2])]
    return float(np.mean(np.abs(P[:, 2]) < 0.01)) if len(P) else 0.0


@pytest.mark.xdist_group("live_cameras")
def test_the_sim_servers_wrist_camera_over_lcm_moves_with_the_arm(wrist):
    endpoints = private_endpoints(wrist)
    server = SimServerProcess(endpoints, cameras=["wrist"], camera_rate=5).start()
    camera = LcmCamera(endpoints, "wrist", image_url(endpoints))
    driver = endpoints.driver_class()(endpoints)
    try:
        driver.connect()
        q0 = driver.read_state().q
        first = _frame_after(camera, time.time())
        assert np.abs(first.T_W_C - _expected(wrist, q0)).max() < 2e-3  # where this process's kinematics put it
        assert _on_table(first) > 0.5  # looking down at the table, through its own pose

        lim = wrist.limits
        goal = np.clip(q0 + np.r_[0.35, np.zeros(wrist.n_arm - 1)], lim.lower + 0.05, lim.upper - 0.05)
        move_through_stalls(driver, goal)
        q1 = driver.read_state().q
        moved = _frame_after(camera, time.time())
    finally:
        driver.close()
        camera.close()
        server.kill()
    assert np.linalg.norm(moved.T_W_C[:3, 3] - first.T_W_C[:3, 3]) > 0.05  # the camera turned with the arm
    assert np.abs(moved.T_W_C - _expected(wrist, q1)).max() < 2e-3
    assert _on_table(moved) > 0.5

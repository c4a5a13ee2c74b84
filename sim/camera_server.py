"""The sim-server's cameras: a process that renders the platform's cameras from the live simulated scene and
publishes them on LCM as drake's ``lcmt_image_array`` (``platforms.transports.images``), as a camera driver would.

It sees the scene as a real camera sees a real robot: the arm's and the hand's joints from their status messages
on the platform's own transports, the objects from the sim-server's ``lcmt_viewer_draw`` on ``SCENE_CHANNEL`` (on
the control port: small messages); it publishes on the image port. It renders into a mirror world of its own, so
the physics loop of the sim-server never waits for a render (hundreds of milliseconds on a CPU), and a stalled or
killed camera process is a camera fault, not a robot fault.

    python -m qdgrasp.sim.camera_server PARENT_PID --platform FOLDER --cameras front,top [--rate 5] [endpoints]
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

import numpy as np

from qdgrasp.platforms.platform import Platform
from qdgrasp.platforms.transports.images import SCENE_CHANNEL, channel, decode_poses, encode, image_url, scene_url
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_viewer_draw
from qdgrasp.platforms.transports.links import open_link
from qdgrasp.sim.camera import render
from qdgrasp.sim.world import World

NICE = 19  # the camera process's niceness: a render (0.1-0.5 s of CPU) must not delay the sim-server's statuses
DEFAULT_RATE = 1.0  # frames/s per camera, at most: a CPU render of 640 x 480 takes 0.1-0.5 s of a 2-core budget


class CameraServer:
    def __init__(self, platform: Platform, cameras: list[str], rate: float = DEFAULT_RATE, seed: int = 0):
        unknown = sorted(set(cameras) - set(platform.config.cameras))
        if unknown:
            raise ValueError(
                f"platform '{platform.name}' has no camera {unknown}; cameras: {sorted(platform.config.cameras)}"
            )
        self.platform, self.cameras, self.period = platform, cameras, 1.0 / rate
        self.world = World(platform, seed=seed)
        transports = platform.config.driver.transports
        g, lim = platform.gripper, platform.description.joint_limits
        self.arm = open_link(transports["arm"], platform.n_arm)
        self.hand = None
        if "hand" in transports:
            lower, upper = [lim[j][0] for j in g.actuated], [lim[j][1] for j in g.actuated]
            self.hand = open_link(transports["hand"], len(g.actuated), lower, upper)
        allow = transports["arm"].allow_network if "arm" in transports else False
        self.bus = LcmBus(image_url(platform), allow)  # publishes only: nothing received on the image port
        self._poses: dict[str, np.ndarray] | None = None  # None until the sim-server's first scene message
        self._lock = threading.Lock()
        self.scene = LcmBus(scene_url(platform), allow)
        self.scene.subscribe(SCENE_CHANNEL, lcmt_viewer_draw, self._on_scene)
        self.scene.start()
        self.stop_event = threading.Event()
        self.sent = 0
        self._seq = 0

    def _on_scene(self, msg) -> bool:
        with self._lock:
            self._poses = decode_poses(msg)
        return True

    def _mirror(self) -> None:
        """Put the mirror world where the statuses and the scene say the real one is."""
        arm = self.arm.latest
        gripper = None
        if self.hand is not None and self.hand.latest is not None:
            gripper = dict(zip(self.platform.gripper.actuated, self.hand.latest.q, strict=True))
        if arm is not None:
            self.world.reset_robot(arm.q, gripper)
        with self._lock:
            poses = dict(self._poses or {})
        for key, T in poses.items():
            if key not in self.world.objects:
                try:
                    self.world.add_object(key, T, key=key)
                except Exception as exc:  # not a catalogue object: nothing to draw (said once)
                    print(f"camera server: cannot draw '{key}': {exc}", file=sys.stderr, flush=True)
                    self.world.objects[key] = -1
                    continue
            if self.world.objects[key] >= 0:
                self.world.set_object_pose(key, T)

    def run(self, on_ready=None) -> None:
        # a rendered image matches the configured intrinsics exactly: pybullet samples at pixel corners
        cams = {
            n: self.platform.config.cameras[n].model_copy(
                update={"cx": self.platform.config.cameras[n].cx - 0.5, "cy": self.platform.config.cameras[n].cy + 0.5}
            )
            for n in self.cameras
        }
        if on_ready:
            on_ready()
        next_tick = time.monotonic()
        while not self.stop_event.is_set():
            if self.arm.latest is None or self._poses is None:  # never a picture of a scene not yet heard of
                self.stop_event.wait(0.01)
                continue
            self._mirror()
            for name, cam in cams.items():
                captured = time.time()  # the frame's stamp: when the scene was as drawn (the render follows)
                frame = render(self.world.client, cam, rng=self.world.rng)
                self._seq += 1
                self.bus.publish(channel(name), encode(frame.rgb, frame.depth, captured, self._seq, name))
                self.sent += 1
            next_tick = max(next_tick + self.period, time.monotonic())
            self.stop_event.wait(max(0.0, next_tick - time.monotonic()))

    def close(self) -> None:
        self.scene.close()
        self.bus.close()
        self.arm.close()
        if self.hand is not None:
            self.hand.close()
        self.world.close()


def main(argv: list[str]) -> int:
    from qdgrasp.platforms import load_platform
    from qdgrasp.sim.process import die_with_parent

    die_with_parent(int(argv[0]))
    os.nice(NICE)  # rendering yields to the robot side's control loop, never the reverse
    ap = argparse.ArgumentParser(prog="qdgrasp.sim.camera_server")
    ap.add_argument("--platform", required=True)
    ap.add_argument("--cameras", required=True, help="comma-separated camera names")
    ap.add_argument("--rate", type=float, default=DEFAULT_RATE)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lcm-url")
    ap.add_argument("--can-channel")
    ap.add_argument("--can-interface")
    args = ap.parse_args(argv[1:])
    platform = load_platform(args.platform).with_endpoints(args.lcm_url, args.can_channel, args.can_interface)
    server = CameraServer(platform, args.cameras.split(","), args.rate, args.seed)
    signal.signal(signal.SIGTERM, lambda *_: server.stop_event.set())
    signal.signal(signal.SIGINT, lambda *_: server.stop_event.set())
    try:
        server.run(on_ready=lambda: print(f"camera server ready: {args.cameras} at {args.rate:g} Hz", flush=True))
    finally:
        server.close()
        print(f"camera server stopped: {server.sent} image arrays sent (pid {os.getpid()})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

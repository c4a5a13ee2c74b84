"""The sim-server's cameras: a process that renders the platform's cameras from the live simulated scene and
publishes them on LCM as drake's ``lcmt_image_array`` (``platforms.transports.images``), as a camera driver would.

It sees the scene as a real camera sees a real robot: the arm's and the hand's joints from their status messages
on the platform's own transports, the objects from the sim-server's ``lcmt_viewer_draw`` on ``SCENE_CHANNEL`` (on
the control port: small messages); it publishes on the image port. It renders into a mirror world of its own, so
the physics loop of the sim-server never waits for a render (hundreds of milliseconds on a CPU), and a stalled or
killed camera process is a camera fault, not a robot fault.

It is as cheap as a camera process can be, so that its frames stay as fresh as a real camera's on a busy machine:
it runs in the sim-server's session (its scheduler autogroup) at niceness ``NICE``, so the robot side's control loop
comes first (a session of its own took a whole share of the CPU from the robot side: status gaps of 150 ms and world:
robot missions failing ``driver_fault`` at load 3); it samples the
arm's statuses (one per ``SAMPLE_PERIOD``, LCM drops the rest unread) instead of decoding a thousand a second; it
draws only at the declared rate, skipping ticks rather than queueing them; an unchanged scene is not drawn again (the
same picture, with the depth noise drawn anew); and a frame whose drawing took longer than ``MAX_LATENCY`` is dropped,
never published: no consumer is handed a picture seconds old. A wrist camera's pose at the frame's stamp travels
just before it (``pose_channel``), so the consumer places the frame where the camera was.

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

from qdgrasp.platforms.depth_noise import add_depth_noise
from qdgrasp.platforms.platform import Platform
from qdgrasp.platforms.transports.images import (
    SCENE_CHANNEL,
    channel,
    decode_poses,
    encode,
    encode_poses,
    image_url,
    pose_channel,
    scene_url,
)
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_viewer_draw
from qdgrasp.platforms.transports.links import open_link
from qdgrasp.sim.camera import as_configured, render
from qdgrasp.sim.world import World
from qdgrasp.stopflag import StopFlag

#: the camera process's niceness in the sim-server's scheduler group: the robot side's statuses come first, yet a
#: render (0.1-0.2 s of CPU) still gets a tenth of a core (19 left it 1.5 %)
NICE = 10
DEFAULT_RATE = 1.0  # frames/s per camera, at most: a CPU render of 640 x 480 takes 0.1-0.2 s of a 2-core budget
SAMPLE_PERIOD = 0.01  # s between the arm statuses the camera process reads (the robot side sends one per ms)
#: s: a frame that took longer to make is dropped, never published: the lcm frame source's default age limit (older
#: is no use to any consumer; a real camera's frames are tens of ms old)
MAX_LATENCY = 2.0
#: rad or m: a smaller change of any joint or object is an unchanged scene, not drawn again (0.1 mm at 1 m, a tenth
#: of these cameras' pixels; a resting object trembles by 0.02 mm in the physics)
MOVED = 1e-4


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
        self._scene = None  # the newest lcmt_viewer_draw, decoded when drawn; None until the sim-server's first
        self._decoded = None  # the scene message ``_poses`` was decoded from
        self._poses: dict[str, np.ndarray] = {}
        self._lock = threading.Lock()
        self.scene = LcmBus(scene_url(platform), allow)
        self.scene.subscribe(SCENE_CHANNEL, lcmt_viewer_draw, self._on_scene)
        self.scene.start()
        for link in (self.arm, self.hand):  # a recent state is all a picture needs: sampled, not every status
            if isinstance(getattr(link, "bus", None), LcmBus):
                link.bus.sample(SAMPLE_PERIOD)
        self.stop_event = StopFlag()  # set by a signal handler too: no lock
        self.sent = self.dropped = self.redrawn = 0
        self._seq = 0
        self._drawn: tuple | None = None  # the scene state the cached pictures show
        self._pictures: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # camera -> (rgb, depth without noise)

    def _on_scene(self, msg) -> bool:
        with self._lock:
            self._scene = msg
        return True

    def _mirror(self) -> bool:
        """Put the mirror world where the statuses and the scene say the real one is; False if it already is."""
        arm = self.arm.latest
        hand = None if self.hand is None or self.hand.latest is None else self.hand.latest.q
        with self._lock:
            scene = self._scene
        if scene is not self._decoded:
            self._poses, self._decoded = decode_poses(scene), scene
        state = (arm.q, hand, self._poses)
        if self._drawn is not None and _same(state, self._drawn):
            return False
        self._drawn = state
        gripper = None if hand is None else dict(zip(self.platform.gripper.actuated, hand, strict=True))
        self.world.reset_robot(arm.q, gripper)
        for key, T in self._poses.items():
            if key not in self.world.objects:
                try:
                    self.world.add_object(key, T, key=key)
                except Exception as exc:  # not a catalogue object: nothing to draw (said once)
                    print(f"camera server: cannot draw '{key}': {exc}", file=sys.stderr, flush=True)
                    self.world.objects[key] = -1
                    continue
            if self.world.objects[key] >= 0:
                self.world.set_object_pose(key, T)
        return True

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
            hand_unheard = self.hand is not None and self.hand.latest is None
            if self.arm.latest is None or hand_unheard or self._scene is None:  # never a scene not yet heard of
                self.stop_event.wait(0.01)
                continue
            captured = time.time()  # the frame's stamp: when the scene was as drawn (the render follows)
            if self._mirror():
                self._pictures.clear()
            for name, cam in cams.items():
                self._shoot(name, cam, captured)
            next_tick = max(next_tick + self.period, time.monotonic())  # late: the missed ticks are skipped
            self.stop_event.wait(max(0.0, next_tick - time.monotonic()))

    def _shoot(self, name: str, cam, captured: float) -> None:
        """One frame of camera ``name`` of the scene as mirrored at ``captured``, published unless it is stale."""
        T_W_C = cam.pose(self.world.link_pose)
        if name not in self._pictures:
            frame = render(self.world.client, as_configured(cam), T_W_C, noise="none")  # the receiver's K
            self._pictures[name] = (frame.rgb, frame.depth)
            self.redrawn += 1
        rgb, depth = self._pictures[name]
        if cam.depth_noise != "none":
            depth = add_depth_noise(depth, cam.fx, cam.fy, cam.depth_noise, self.world.rng)
        self._seq += 1
        msg = encode(rgb, depth, captured, self._seq, name)
        if time.time() - captured > MAX_LATENCY:  # starved while drawing: a picture this old is no camera's
            self.dropped += 1
            return
        if cam.on_link:  # first: the consumer places each frame where the camera was at its stamp
            self.bus.publish(pose_channel(name), encode_poses({name: T_W_C}, captured))
        self.bus.publish(channel(name), msg)
        self.sent += 1

    def close(self) -> None:
        self.scene.close()
        self.bus.close()
        self.arm.close()
        if self.hand is not None:
            self.hand.close()
        self.world.close()


def _same(state: tuple, drawn: tuple) -> bool:
    """Two scene states (arm joints, hand joints or None, object poses) that no joint or object tells apart by more
    than ``MOVED``: the same picture."""
    (q, hand, poses), (q0, hand0, poses0) = state, drawn
    if np.abs(q - q0).max() > MOVED or (hand is None) != (hand0 is None):
        return False
    if hand is not None and np.abs(hand - hand0).max() > MOVED:
        return False
    return poses.keys() == poses0.keys() and all(np.abs(poses[k] - poses0[k]).max() <= MOVED for k in poses)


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
    signal.signal(signal.SIGTERM, server.stop_event.on_signal)
    signal.signal(signal.SIGINT, server.stop_event.on_signal)
    try:
        server.run(on_ready=lambda: print(f"camera server ready: {args.cameras} at {args.rate:g} Hz", flush=True))
    finally:
        server.close()
        print(
            f"camera server stopped: {server.sent} image arrays sent, {server.dropped} dropped as stale, "
            f"{server.redrawn} drawings (pid {os.getpid()})",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Simulation benchmark: pybullet steps/s with a platform's robot + a catalogue object on the table, and RGB-D render
time at 320x240 and 640x480 with the D435 noise model.

Baseline in the same run: the bare pybullet scene the stack-notes quote (a plane + the robot, no object, no
controllers), i.e. the limit our world can approach.

    python bench/sim.py [--platform fr3] [--object mug] [--steps 20000] [--out docs/bench/sim.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from datetime import date

import numpy as np
import pybullet as pb

from qdgrasp.platforms import first_platform, load_platform
from qdgrasp.platforms.config import Camera, Pose
from qdgrasp.sim.camera import render
from qdgrasp.sim.world import World


def steps_per_s(world: World, steps: int, control: bool) -> float:
    q = world.platform.home
    t0 = time.perf_counter()
    for _ in range(steps):
        if control:
            world.command_arm(q)
        pb.stepSimulation(physicsClientId=world.client)
    return steps / (time.perf_counter() - t0)


def bare_baseline(platform, steps: int) -> float:
    client = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=client)
    pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client), physicsClientId=client)
    pb.loadURDF(str(platform.description.urdf_path), useFixedBase=True, physicsClientId=client)
    t0 = time.perf_counter()
    for _ in range(steps):
        pb.stepSimulation(physicsClientId=client)
    rate = steps / (time.perf_counter() - t0)
    pb.disconnect(client)
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", help="default: the first discovered platform that has a camera")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--out")
    args = ap.parse_args()
    args.platform = args.platform or first_platform("has a camera", lambda p: bool(p.config.cameras))
    platform = load_platform(args.platform)
    world = World(platform)
    T = np.eye(4)
    T[:3, 3] = [0.55, 0.0, 0.0]
    world.add_object(args.object, T)
    world.step(240)  # let it settle
    result = {
        "date": str(date.today()),
        "cpus": os.cpu_count(),
        "platform": args.platform,
        "object": args.object,
        "baseline_bare_steps_per_s": bare_baseline(platform, args.steps),
        "world_steps_per_s": steps_per_s(world, args.steps, control=False),
        "world_with_arm_control_steps_per_s": steps_per_s(world, args.steps, control=True),
    }
    result["ratio_to_baseline"] = result["world_with_arm_control_steps_per_s"] / result["baseline_bare_steps_per_s"]
    cam = platform.config.cameras[next(iter(platform.config.cameras))]
    for w, h in ((320, 240), (640, 480)):
        scaled = Camera(
            width=w,
            height=h,
            fx=cam.fx * w / cam.width,
            fy=cam.fy * h / cam.height,
            cx=cam.cx * w / cam.width,
            cy=cam.cy * h / cam.height,
            T_W_C=Pose(**cam.T_W_C.model_dump()),
            depth_noise="d435",
        )
        times = []
        rng = np.random.default_rng(0)
        for _ in range(args.frames):
            t0 = time.perf_counter()
            render(world.client, scaled, rng=rng)
            times.append(time.perf_counter() - t0)
        result[f"render_{w}x{h}_ms_median"] = 1e3 * float(np.median(times))
    world.close()
    print(json.dumps(result, indent=2))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()

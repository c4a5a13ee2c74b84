"""Simulation benchmark: pybullet steps/s with a platform's robot + a catalogue object on the table, and RGB-D render
time at 320x240 and 640x480 with the D435 noise model.

Baseline in the same run: the bare pybullet scene the stack-notes quote (a plane + the robot, no object, no
controllers), i.e. the limit our world can approach. The step rows are measured interleaved: every scene is built
first, then each round steps every scene in turn (order rotating), so a change of machine load hits all rows alike;
medians over the rounds, and the world/bare ratio per round. One more row lets the resting object sleep (pybullet's
activation state; not what the shipped world does).

    python bench/sim.py [--platform fr3] [--object mug] [--steps 20000] [--rounds 10] [--out runs/bench/sim.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np
import pybullet as pb

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _load import cpu_model

from qdgrasp.platforms import first_platform, load_platform
from qdgrasp.platforms.config import Camera, Pose
from qdgrasp.sim.camera import render
from qdgrasp.sim.world import World


def bare_scene(platform) -> int:
    client = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=client)
    pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client), physicsClientId=client)
    pb.loadURDF(str(platform.description.urdf_path), useFixedBase=True, physicsClientId=client)
    return client


def world_scene(platform, obj: str, sleeping: bool) -> World:
    world = World(platform)
    T = np.eye(4)
    T[:3, 3] = [0.55, 0.0, 0.0]
    body = world.add_object(obj, T)
    if sleeping:
        pb.changeDynamics(body, -1, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING, physicsClientId=world.client)
    world.step(240)  # let it settle
    return world


def rate(client: int, steps: int, command=None) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        if command is not None:
            command()
        pb.stepSimulation(physicsClientId=client)
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", help="default: the first discovered platform that has a camera")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--steps", type=int, default=20000, help="per row, in all rounds")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    args.platform = args.platform or first_platform("has a camera", lambda p: bool(p.config.cameras))
    platform = load_platform(args.platform)
    bare = bare_scene(platform)
    world = world_scene(platform, args.object, sleeping=False)
    asleep = world_scene(platform, args.object, sleeping=True)
    q = platform.home
    rows = {
        "baseline_bare_steps_per_s": (bare, None),
        "world_steps_per_s": (world.client, None),
        "world_with_arm_control_steps_per_s": (world.client, lambda: world.command_arm(q)),
        "world_object_sleeping_steps_per_s": (asleep.client, None),
    }
    per = max(1, args.steps // args.rounds)
    rates: dict[str, list[float]] = {k: [] for k in rows}
    names = list(rows)
    for r in range(args.rounds):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            client, command = rows[name]
            rates[name].append(rate(client, per, command))
    result = {
        "date": str(date.today()),
        "cpus": os.cpu_count(),
        "cpu_model": cpu_model(),
        "platform": args.platform,
        "object": args.object,
        "rounds": args.rounds,
        "steps_per_round": per,
        **{k: float(np.median(v)) for k, v in rates.items()},
        "per_round": rates,
    }
    ratios = np.array(rates["world_with_arm_control_steps_per_s"]) / np.array(rates["baseline_bare_steps_per_s"])
    result["ratio_to_baseline"] = float(np.median(ratios))
    result["ratio_to_baseline_range"] = [float(ratios.min()), float(ratios.max())]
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
    asleep.close()
    pb.disconnect(bare)
    print(json.dumps({k: v for k, v in result.items() if k != "per_round"}, indent=2))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()

"""Grasp success with ``world: robot`` (the hardware configuration: the mission knows only endpoints) against a
sim-server in another process, beside ``world: sim`` (everything in this process) in the same run, interleaved, on
the same random reachable mug poses. Success is the simulation's: in the hand and off the table (``world: sim``),
up 3 cm above where it was placed by the sim-server's own object poses (``world: robot``).

Both worlds run the same tree with the same options, so the comparison is of the paths alone: in particular the
same ``sim_check`` (``--sim-check``, default on). Left at ``auto`` it is on in ``world: sim`` and off in
``world: robot``, and the two would differ by the check rather than by the hardware path.

    python bench/robot_world.py [--platforms fr3,ur5_sih] [--poses 30] [--sim-check on|off|auto] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform as host
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

from qdgrasp.platforms import available, load_platform
from qdgrasp.platforms.transports.images import SceneListener, scene_url
from qdgrasp.sim.process import SimServerProcess, private_endpoints
from qdgrasp.skills.mission import Executive, Mission
from qdgrasp.skills.mission.session import reachable_pose, robot_world

OBJECT = "mug"


def _task(sim_check: str) -> dict:
    return {"tree": "grasp", "params": {"object": OBJECT, "sim_check": sim_check}}


def _sim(name: str, seed: int, runs: Path, sim_check: str) -> dict:
    mission = Mission.model_validate(
        {
            "platform": name,
            "world": {"kind": "sim", "objects": [{"name": OBJECT, "pose": "random"}]},
            "tasks": [_task(sim_check)],
        }
    )
    t = time.perf_counter()
    r = Executive(mission, "sim", seed=seed, runs=runs, progress=lambda *_: None).run().results[0]
    return _outcome(r, bool(r.ok and r.held), t)


def _robot(name: str, seed: int, runs: Path, sim_check: str) -> dict:
    platform = private_endpoints(load_platform(name))
    camera = next(iter(platform.config.cameras))
    T = reachable_pose(platform, OBJECT, np.random.default_rng(seed))  # the pose world: sim draws for this seed
    mission = Mission.model_validate(
        {
            "platform": name,
            "world": robot_world(platform, camera),
            "tasks": [_task(sim_check)],
        }
    )
    t = time.perf_counter()
    server = SimServerProcess(platform, objects={OBJECT: T}, cameras=[camera]).start()
    scene = SceneListener(scene_url(platform))
    try:
        r = Executive(mission, "robot", seed=seed, runs=runs, progress=lambda *_: None).run().results[0]
        now = scene.pose(OBJECT)
    finally:
        scene.close()
        server.stop()
    lifted = now is not None and now[2, 3] > T[2, 3] + 0.03
    return _outcome(r, bool(r.ok and lifted), t)


def _outcome(r, success: bool, t: float) -> dict:
    """One task's record: what the tree said, what the simulation confirms, the seconds since ``t``."""
    seconds = time.perf_counter() - t
    return {"ok": r.ok, "success": success, "reason": r.reason, "message": r.message, "seconds": seconds}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", help="default: every discovered platform with a mug repertoire and a camera")
    ap.add_argument("--poses", type=int, default=30)
    ap.add_argument("--sim-check", default="on", choices=("on", "off", "auto"), help="the tree's sim_check, both")
    ap.add_argument("--out", type=Path)
    argv = sys.argv[1:] if argv is None else argv
    args = ap.parse_args(argv)
    names = (
        args.platforms.split(",")
        if args.platforms
        else [
            n
            for n in available()
            if (load_platform(n).folder / "repertoires" / f"{OBJECT}.npz").exists() and load_platform(n).config.cameras
        ]
    )
    runs = Path("runs") / "bench" / f"robot_world-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}-{os.getpid()}"
    load = os.getloadavg()[0]
    rows = []
    for name in names:
        sim, robot = [], []
        for seed in range(args.poses):
            sim.append(_sim(name, seed, runs, args.sim_check))
            robot.append(_robot(name, seed, runs, args.sim_check))
            said = {
                kind: "ok" if r["success"] else f"{r['reason']} ({r['message']})"
                for kind, r in (("sim", sim[-1]), ("robot", robot[-1]))
            }
            print(f"{name} pose {seed + 1}/{args.poses}: sim {said['sim']}, robot {said['robot']}", flush=True)
        row = {"platform": name, "poses": args.poses, "sim_check": args.sim_check}
        for kind, res in (("sim", sim), ("robot", robot)):
            row[kind] = {
                "success": float(np.mean([r["success"] for r in res])),
                "false_successes": sum(r["ok"] and not r["success"] for r in res),
                "seconds_median": float(np.median([r["seconds"] for r in res])),
                "failures": [r["reason"] for r in res if not r["success"]],
                "failure_messages": [r["message"] for r in res if not r["success"]],
            }
        rows.append(row)
        print(f"{name}: success world: sim {row['sim']['success']:.0%}, world: robot {row['robot']['success']:.0%}")
    if args.out:
        args.out.write_text(
            json.dumps(
                {
                    "date": date.today().isoformat(),
                    "machine": f"{host.node()} {os.cpu_count()} cores",
                    "load_before": load,
                    "load_after": os.getloadavg()[0],
                    "command": "python bench/robot_world.py " + " ".join(argv),
                    "rows": rows,
                },
                indent=1,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

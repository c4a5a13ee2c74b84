"""Closed-loop grasping in simulation: success (the simulation's truth: in the hand, off the table) against the object's
speed on a conveyor and the size of a push, the reactive tree (trees/grasp_dynamic.yaml) beside the open-loop
pipeline (trees/grasp.yaml) on the same seeds in the same run; grasp time, trajectory switches, replans and the
tracking rate achieved.

    python bench/dynamic.py --runs 30 [--platforms fr3,ur5_sih] [--objects mug,tomato_soup_can] \\
        [--speeds 0,1,2,3,5] [--pushes 3,5,8] [--lead 0] [--reachable-for 0] [--decimate 2] [--out FILE.json]

Speeds in cm/s along a direction drawn per seed; pushes in cm, turned by up to 45 deg, at a moment drawn in the first
seconds of motion (the world's clock runs while the robot moves). Each run gets its own folder under runs/bench/.
"""

from __future__ import annotations

import argparse
import json
import os
import platform as host
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _load import cpu_model

from qdgrasp.skills.mission import Executive, Mission

PIPELINES = {"open_loop": "grasp", "closed_loop": "grasp_dynamic"}


def scenario(kind: str, size: float, seed: int, lead: float = 0.0, reachable_for: float = 0.0) -> dict:
    """The object's motion for one run: conveyor at ``size`` cm/s (starting ``lead`` s upstream of the drawn pose,
    which is drawn where the object stays reachable for ``reachable_for`` s), or a push of ``size`` cm; drawn from
    the seed."""
    rng = np.random.default_rng(1000 + seed)
    if kind == "conveyor":
        return {
            "kind": "conveyor",
            "speed": size / 100,
            "direction": float(rng.uniform(-180, 180)),
            "lead": lead,
            "reachable_for": reachable_for,
        }
    return {
        "kind": "push",
        "distance": size / 100,
        "turn": float(rng.uniform(-45, 45)),
        "direction": float(rng.uniform(-180, 180)),
        "window": [0.5, 3.0],
    }


def mission(platform: str, obj: str, tree: str, motion: dict, params: dict | None = None) -> Mission:
    return Mission.model_validate(
        {
            "platform": platform,
            "world": {"kind": "sim", "objects": [{"name": obj, "pose": "random", "motion": motion}]},
            "tasks": [{"tree": tree, "params": {"object": obj, **(params or {})}, "timeout": 600}],
        }
    )


def one(
    platform: str,
    obj: str,
    pipeline: str,
    kind: str,
    size: float,
    seed: int,
    runs_dir: Path,
    lead: float = 0.0,
    reachable_for: float = 0.0,
    decimate: int = 2,
) -> dict:
    params = {"decimate": decimate} if pipeline == "closed_loop" else {}
    ex = Executive(
        mission(platform, obj, PIPELINES[pipeline], scenario(kind, size, seed, lead, reachable_for), params),
        f"dyn-{pipeline}",
        seed=seed,
        runs=runs_dir,
        progress=lambda *_: None,
    )
    t0 = time.perf_counter()
    (r,) = ex.run().results
    follows = [json.loads(p.read_text()) for p in sorted(Path(ex.run_dir).glob("follow_*.json"))]
    tracking = [f["tracking"] for f in follows if f["tracking"]["frames"]]
    return {
        "seed": seed,
        "ok": r.ok,
        "held": bool(r.held),
        "reason": r.reason,
        "task_s": r.seconds,
        "mission_s": time.perf_counter() - t0,
        "attempts": sum(f["code"] in ("grasp_failed", "target_moved_away") for f in r.failures) + 1,
        "splices": sum(f["splices"] for f in follows),
        "refused": sum(f["refused"] for f in follows),
        "switches": sum(f["switches"] for f in follows),
        "replans": sum(f["replans"] for f in follows) + sum(f["code"] == "target_moved_away" for f in r.failures),
        "blind": sum(f["blind"] for f in follows),
        "tracker_hz": float(np.mean([t["tracker_hz"] for t in tracking])) if tracking else None,
        "loop_hz": float(np.mean([t["loop_hz"] for t in tracking])) if tracking else None,
        "track_losses": sum(t["losses"] for t in tracking),
    }


def cell(results: list[dict]) -> dict:
    ok = [x for x in results if x["ok"] and x["held"]]
    hz = [x["tracker_hz"] for x in results if x["tracker_hz"]]
    loop = [x["loop_hz"] for x in results if x["loop_hz"]]
    return {
        "runs": len(results),
        "success": float(np.mean([x["ok"] and x["held"] for x in results])),
        "false_successes": sum(x["ok"] and not x["held"] for x in results),
        "grasp_s_median": float(np.median([x["task_s"] for x in ok])) if ok else None,
        "switches": sum(x["switches"] for x in results),
        "replans": sum(x["replans"] for x in results),
        "splices": sum(x["splices"] for x in results),
        "refused_splices": sum(x["refused"] for x in results),
        "tracker_hz_mean": float(np.mean(hz)) if hz else None,
        "loop_hz_mean": float(np.mean(loop)) if loop else None,
        "failures": [x["reason"] for x in results if not (x["ok"] and x["held"])],
        "runs_detail": results,
    }


def _floats(s: str) -> list[float]:
    return [float(x) for x in s.split(",") if x.strip()]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", default="fr3,ur5_sih")
    ap.add_argument("--objects", default="mug,tomato_soup_can")
    ap.add_argument("--speeds", default="0,1,2,3,5", help="conveyor speeds, cm/s")
    ap.add_argument("--pushes", default="3,5,8", help="push sizes, cm ('' for none)")
    ap.add_argument("--pipelines", default="open_loop,closed_loop")
    ap.add_argument("--lead", type=float, default=0.0, help="s: conveyors start this long upstream of the pose")
    ap.add_argument(
        "--reachable-for",
        type=float,
        default=0.0,
        help="s: a conveyor's object is placed where it stays in the robot's reach this long (0: anywhere reachable)",
    )
    ap.add_argument(
        "--decimate", type=int, default=2, help="the closed loop's live track reads every so many pixels (1: 640x480)"
    )
    ap.add_argument("--runs", type=int, default=30, help="runs per cell (seeds 0..runs-1, the same for each pipeline)")
    ap.add_argument("--out", help="results file (default: results.json in this run's own folder under runs/bench/)")
    args = ap.parse_args(argv)
    run_dir = Path("runs") / "bench" / f"dynamic-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}-{os.getpid()}"
    run_dir.mkdir(parents=True, exist_ok=True)
    out_path = Path(args.out) if args.out else run_dir / "results.json"
    cells = [("conveyor", s) for s in _floats(args.speeds)] + [("push", s) for s in _floats(args.pushes)]
    out = {
        "machine": f"{host.node()} ({cpu_model()}), {host.python_version()}, load {os.getloadavg()[0]:.1f}",
        "date": time.strftime("%Y-%m-%d"),
        "decimate": args.decimate,
        "command": "python bench/dynamic.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "results": [],
    }
    for p in args.platforms.split(","):
        for obj in args.objects.split(","):
            for kind, size in cells:
                for pipeline in args.pipelines.split(","):
                    rs = []
                    for seed in range(args.runs):
                        extra = (args.lead, args.reachable_for, args.decimate)
                        rs.append(one(p, obj, pipeline, kind, size, seed, run_dir, *extra))
                        x = rs[-1]
                        print(
                            f"  {p} {obj} {kind} {size:g} {pipeline} seed {seed}: "
                            f"{'ok' if x['ok'] and x['held'] else x['reason']} ({x['task_s']:.0f} s, "
                            f"{x['splices']} splices, {x['switches']} switches, {x['replans']} replans)",
                            flush=True,
                        )
                    c = {"platform": p, "object": obj, "scenario": kind, "size": size, "pipeline": pipeline, **cell(rs)}
                    out["results"].append(c)
                    out_path.write_text(json.dumps(out, indent=1))  # as it goes: a long run keeps what it measured
                    print(f"{p} {obj} {kind} {size:g} {pipeline}: success {c['success']:.0%} of {len(rs)}", flush=True)
    print(f"wrote {out_path}")
    return out


if __name__ == "__main__":
    main()

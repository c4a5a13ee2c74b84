"""End-to-end grasp missions in simulation: success rate (confirmed by the simulation), time per grasp, time per
stage and the tree's tick overhead, per platform, over random reachable poses; beside the paper's ~0.61 success on
real robots, which is the reference: no simulated run of the paper's system exists to run here.

    python bench/grasp.py --runs 50 [--faces all] [--out FILE.json] [--missions DIR]

``--faces all``: a cell per stable face the platform's repertoires of the object cover, the object resting on it
at a random pose its repertoire reaches (the mission's ``face``); the missions find the face from the pose.

Each run gets its own folder, runs/bench/grasp-<UTC time>-<pid>/, holding the missions' logs and, unless ``--out``
names another file, results.json: two runs never share a folder and nothing committed is overwritten.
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

from qdgrasp.errors import QDGraspError
from qdgrasp.platforms import available, load_platform, with_repertoires
from qdgrasp.skills.grasp.repertoire import Repertoire, repertoire_files
from qdgrasp.skills.mission import Executive, Mission

PAPER_SUCCESS = 0.61


def mission(platform: str, obj: str, face: int | None = None) -> Mission:
    placed = {"name": obj, "pose": "random"} | ({} if face is None else {"face": face})
    return Mission.model_validate(
        {
            "platform": platform,
            "world": {"kind": "sim", "objects": [placed]},
            "tasks": [{"tree": "grasp", "params": {"object": obj}, "timeout": 120}],
        }
    )


def covered_faces(platform: str, obj: str) -> list[int]:
    """The stable faces of ``obj`` that ``platform``'s repertoires cover."""
    return sorted({Repertoire.load(f).face for f in repertoire_files(load_platform(platform), obj)})


def run(platform: str, obj: str, runs: int, runs_dir: Path, face: int | None = None) -> dict:
    results, no_mission = [], []
    cell = platform if face is None else f"{platform} face {face}"
    for seed in range(runs):
        t0 = time.perf_counter()
        try:
            report = Executive(
                mission(platform, obj, face), f"bench-{platform}", seed=seed, runs=runs_dir, progress=lambda *_: None
            ).run()
        except QDGraspError as exc:  # no mission to set up (e.g. no reachable pose on this face found): say so
            print(f"  {cell} {seed + 1}/{runs}: no mission: {exc}", flush=True)
            no_mission.append(str(exc))
            continue
        r = report.results[0]
        results.append(
            {
                "seed": seed,
                "ok": r.ok,
                "held": r.held,
                "reason": r.reason,
                "task_s": r.seconds,
                "mission_s": time.perf_counter() - t0,
                "stages": r.stages,
                "tick_ms": r.tick_ms,
                "attempts": sum(f["code"] == "grasp_failed" for f in r.failures) + 1,
            }
        )
        done = np.mean([x["ok"] and bool(x["held"]) for x in results])
        print(f"  {cell} {seed + 1}/{runs}: {'ok' if r.ok else r.reason:<24} success so far {done:.0%}", flush=True)
    if not results:
        return {"platform": platform, "object": obj, "face": face, "runs": 0, "success": None, "no_mission": no_mission}
    stages = sorted({k for x in results for k in x["stages"]})
    ok = [x for x in results if x["ok"]]
    return {
        "platform": platform,
        "object": obj,
        "face": face,
        "runs": len(results),
        "no_mission": no_mission,  # seeds for which no mission could be set up: listed, not counted as failures
        "success": float(np.mean([x["ok"] and bool(x["held"]) for x in results])),
        "false_successes": sum(x["ok"] and not x["held"] for x in results),  # reported SUCCESS, nothing in the hand
        "missed_successes": sum(not x["ok"] and bool(x["held"]) for x in results),  # held, but reported a failure
        "first_attempt_success": float(np.mean([x["ok"] and x["attempts"] == 1 for x in results])),
        "task_s_median": float(np.median([x["task_s"] for x in ok])) if ok else None,
        "mission_s_median": float(np.median([x["mission_s"] for x in results])),
        "stage_s_median": {k: float(np.median([x["stages"].get(k, 0.0) for x in ok])) for k in stages} if ok else {},
        "tick_ms_mean": float(np.mean([x["tick_ms"] for x in results])),
        "failures": [x["reason"] for x in results if not x["ok"]],
        "paper_success_real": PAPER_SUCCESS,
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", help="comma-separated (default: every discovered one with a repertoire of --object)")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument(
        "--faces",
        help="'all': a cell per stable face the repertoires cover; or comma-separated faces (default: one cell, the "
        "pose a random mission draws)",
    )
    ap.add_argument("--out", help="results file (default: results.json in this run's own folder under runs/bench/)")
    ap.add_argument("--missions", help="folder for the missions' run folders (default: this run's own folder)")
    args = ap.parse_args(argv)
    has = with_repertoires(args.object)
    args.platforms = args.platforms or ",".join(n for n in available() if has(load_platform(n)))
    run_dir = Path("runs") / "bench" / f"grasp-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}-{os.getpid()}"
    missions = Path(args.missions) if args.missions else run_dir
    missions.mkdir(parents=True, exist_ok=True)
    out_path = Path(args.out) if args.out else run_dir / "results.json"
    print(f"missions' logs and artefacts in {missions}", flush=True)
    out = {
        "machine": f"{host.node()} ({cpu_model()}), {host.python_version()}",
        "date": time.strftime("%Y-%m-%d"),
        "command": " ".join(["python", "bench/grasp.py", *(sys.argv[1:] if argv is None else argv)]),
        "results": [],
    }
    for p in args.platforms.split(","):
        if args.faces == "all":
            faces: list[int | None] = covered_faces(p, args.object)
        else:
            faces = [int(f) for f in args.faces.split(",")] if args.faces else [None]
        for face in faces:
            res = run(p, args.object, args.runs, missions, face)
            out["results"].append(res)
            if res["success"] is None:
                continue
            print(
                f"{p}{'' if face is None else f' face {face}'}: success {res['success']:.0%} over {res['runs']} poses "
                f"(paper, real robots: {PAPER_SUCCESS:.0%}); median {res['task_s_median']} s per grasp task; tick "
                f"{res['tick_ms_mean']:.2f} ms"
            )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(out, indent=2))
    print(f"wrote {out_path}")
    return out


if __name__ == "__main__":
    main()

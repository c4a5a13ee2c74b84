"""The simulation check's cost and verdicts: Filter alone (the baseline) and Filter + the check of the top
candidates, per object pose, in the same run; and whether the checked grasps succeed when executed.

For ``--poses`` random poses of the object resting on the table (its repertoire's face, random yaw and position in
reach), the Filter stage runs on the true pose (as a perfect perception would give it), then the check replays the
first ``--top`` candidates in a physics copy. The execution of the first candidate that passes, and of the first
candidate Filter ranked without the check, runs in a fresh simulation with the object at the true pose (what the
check is for: grasps that succeed). Seconds are wall and CPU per pose.

Agreement: each of the first ``--top`` candidates is also checked and executed on its own (not only until one
passes), so every (predicted, executed) pair counts. ``--pose-error MM,DEG``: the perceived pose is the truth moved
by MM mm in a random horizontal direction and turned DEG degrees about the vertical (random sign); Filter and the
check see only that estimate, the execution meets the object at the truth (what the check cannot see).

    python bench/simcheck.py [--platform fr3] [--object mug] [--poses 10] [--top 3] [--pose-error 0,0]
        [--tolerance 0,0] [--out F.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from datetime import date

import numpy as np

from qdgrasp.platforms import load_platform
from qdgrasp.skills.grasp.adapt import adapt
from qdgrasp.skills.grasp.feasible import NoFeasibleTrajectory, adapt_to_hypotheses, find_candidates
from qdgrasp.skills.grasp.repertoire import find_repertoire
from qdgrasp.skills.grasp.simcheck import PhysicsCopy, check_candidates, parse_tolerance, tolerance_poses
from qdgrasp.skills.grasp.train.evaluate import Evaluator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--platform", default="fr3")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--poses", type=int, default=10)
    ap.add_argument("--top", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pose-error", default="0,0", help="MM,DEG: the perceived pose's error (default none)")
    ap.add_argument("--tolerance", default="0,0", help="MM,DEG: the check's tolerance (SimCheck's; default off)")
    ap.add_argument("--out")
    args = ap.parse_args()
    err_mm, err_deg = map(float, args.pose_error.split(","))
    tolerance = parse_tolerance(args.tolerance)
    platform = load_platform(args.platform)
    rep = find_repertoire(platform, args.object)
    rng = np.random.default_rng(args.seed)
    copy = PhysicsCopy(platform, rep.object, 0.0)
    truth = Evaluator.at_repertoire(rep)
    rows = []
    try:
        while len(rows) < args.poses:
            xy = rep.T_W_Osim[:2, 3] + rng.uniform(-0.12, 0.12, 2)
            yaw = rng.uniform(-np.pi, np.pi)
            T = rep.T_W_Osim.copy()  # the repertoire's face, turned about the vertical and moved
            c, s = np.cos(yaw), np.sin(yaw)
            Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            T[:3, :3] = Rz @ rep.T_W_Osim[:3, :3]
            T[:2, 3] = xy
            true_T = T.copy()
            turn = np.radians(err_deg) * rng.choice([-1.0, 1.0])
            c, s, d = np.cos(turn), np.sin(turn), rng.uniform(-np.pi, np.pi)
            T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T[:3, :3]
            T[:2, 3] += err_mm / 1000.0 * np.array([np.cos(d), np.sin(d)])
            adapted = adapt_to_hypotheses(rep, T[None])
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                cands = find_candidates(platform, rep, adapted, platform.home, 0.0, "robust", 10)
            except NoFeasibleTrajectory:
                continue
            f_wall, f_cpu = time.perf_counter() - t0, time.process_time() - c0
            _, results = check_candidates(copy, rep, cands, args.top, tolerance=tolerance)
            c_wall, c_cpu = time.perf_counter() - t0 - f_wall, time.process_time() - c0 - f_cpu
            pose = adapted.best

            def execute(k, pose=pose, true_T=true_T):
                t = rep.trajectories[k]
                offset = np.linalg.inv(truth.T_W_Osim) @ true_T
                return truth.replay(adapt(t.tcp_poses, rep.T_W_Osim, pose), t.closing_index, t.synergy, offset).success

            first = cands.items[0].index
            passed = [r.index for r in results if r.success]
            copy.place(pose)  # agreement: every one of the top candidates checked and executed
            around = tolerance_poses(pose, *tolerance)
            pairs = [
                [
                    bool(copy.check(c.index, c.verdict, rep.trajectories[c.index].synergy, around).success),
                    bool(execute(c.index)),
                ]
                for c in cands.items[: args.top]
            ]
            rows.append(
                {
                    "filter_s": f_wall,
                    "filter_cpu_s": f_cpu,
                    "check_s": c_wall,
                    "check_cpu_s": c_cpu,
                    "checked": len(results),
                    "passed": len(passed),
                    "per_candidate_s": c_wall / max(1, len(results)),
                    "unchecked_first_succeeds": bool(execute(first)),
                    "checked_first_succeeds": bool(execute(passed[0])) if passed else None,
                    "predicted_executed": pairs,
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    finally:
        copy.close()
        truth.close()
    med = {k: float(np.median([r[k] for r in rows])) for k in ("filter_s", "check_s", "per_candidate_s")}
    stage = float(np.median([r["filter_s"] + r["check_s"] for r in rows]))
    ok_checked = [r["checked_first_succeeds"] for r in rows if r["checked_first_succeeds"] is not None]
    summary = {
        "platform": args.platform,
        "object": rep.object,
        "poses": len(rows),
        "top": args.top,
        "median": med,
        "median_filter_plus_check_s": stage,
        "success_unchecked_first": float(np.mean([r["unchecked_first_succeeds"] for r in rows])),
        "success_checked_first": float(np.mean(ok_checked)) if ok_checked else None,
        "no_candidate_passed": sum(r["passed"] == 0 for r in rows),
        "pose_error_mm_deg": [err_mm, err_deg],
        "tolerance_mm_deg": list(tolerance),
        "agreement": _agreement([p for r in rows for p in r["predicted_executed"]]),
        "load": os.getloadavg(),
        "date": str(date.today()),
    }
    print(json.dumps(summary, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"summary": summary, "rows": rows}, f, indent=1)


def _agreement(pairs: list[list[bool]]) -> dict:
    """The check's verdicts against the executions: counts of each (predicted, executed) pair, the share that agree,
    and the executed success rate among the passed and among the rejected."""
    n = {f"{'pass' if p else 'fail'}_{'grasped' if e else 'missed'}": 0 for p in (True, False) for e in (True, False)}
    for p, e in pairs:
        n[f"{'pass' if p else 'fail'}_{'grasped' if e else 'missed'}"] += 1
    passed, failed = n["pass_grasped"] + n["pass_missed"], n["fail_grasped"] + n["fail_missed"]
    return {
        "pairs": len(pairs),
        **n,
        "agree": (n["pass_grasped"] + n["fail_missed"]) / max(1, len(pairs)),
        "success_if_passed": n["pass_grasped"] / passed if passed else None,
        "success_if_failed": n["fail_grasped"] / failed if failed else None,
    }


if __name__ == "__main__":
    main()

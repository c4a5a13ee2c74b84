"""Approach planning benchmark: FR3 from home to random free goals, on a table, straight (our fast path: the segment
checked, no OMPL) and with a 3 cm box blocking the straight segment (OMPL RRTConnect + shortcutting + dense
re-check), then toppra; medians and maxima.

Baseline on the same queries, interleaved with ours: OMPL's RRTConnect as one sets it up by hand (no fast path, no
shortcutting or vertex reduction, its raw path), with the same collision checker and the same motion check, so both
return paths that pass the dense re-check; then the same toppra. Its path is what costs: longer and slower to
execute.

    python bench/plan.py [--queries 30] [--out runs/bench/plan.json]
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
from ompl import base as ob
from ompl import geometric as og

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_plan import _block_straight_line

from qdgrasp.platforms import first_platform, load_platform
from qdgrasp.skills.grasp.plan import (
    DENSE_STEP,
    PlanningError,
    _MotionValidator,
    find_collision,
    plan_joint_path,
    time_parameterize,
)

NAMES = ("plan_s", "toppra_s", "waypoints", "length_ratio", "duration_s")


def baseline_plan(checker, q0: np.ndarray, q1: np.ndarray, seed: int, time_limit: float = 1.0) -> np.ndarray:
    """Plain OMPL RRTConnect: the same validity and motion checks as ours, no fast path, no path simplification."""
    from ompl import util as ou

    n, lim = len(q0), checker.platform.limits
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(seed + 1)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(lim.lower[i]))
        bounds.setHigh(i, float(lim.upper[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: not checker.in_collision(np.array(s[0:n])))
    si = ss.getSpaceInformation()
    validator = _MotionValidator(si, checker, DENSE_STEP)
    si.setMotionValidator(validator)
    start, goal = space.allocState(), space.allocState()
    start[0:n], goal[0:n] = q0, q1
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))
    ss.setup()
    ss.solve(time_limit)
    if not ss.haveExactSolutionPath():
        raise PlanningError("baseline: no path")
    path = ss.getSolutionPath()
    return np.array([path.getState(k)[0:n] for k in range(path.getStateCount())], dtype=float)


def run_one(fn, checker, q0, q1, seed: int) -> tuple | None:
    """(plan s, toppra s, waypoints, length / straight length, duration s, passes the dense re-check), or None."""
    t0 = time.perf_counter()
    try:
        path = fn(checker, q0, q1, seed=seed)
    except PlanningError:
        return None
    t1 = time.perf_counter()
    traj = time_parameterize(path, checker.platform.limits)
    t2 = time.perf_counter()
    length = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)) / np.linalg.norm(q1 - q0)
    return (t1 - t0, t2 - t1, len(path), length, traj.duration, find_collision(checker, path) is None)


def stats(rows: list) -> dict:
    r = np.array([x[:5] for x in rows]) if rows else np.zeros((0, 5))
    return {
        "queries": len(rows),
        "dense_recheck_passed": int(sum(x[5] for x in rows)),
        "median": dict(zip(NAMES, np.median(r, axis=0).tolist(), strict=True)) if rows else None,
        "max": dict(zip(NAMES, r.max(axis=0).tolist(), strict=True)) if rows else None,
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", help="default: the first discovered platform")
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    p = load_platform(args.platform or first_platform())
    kin = p.kinematics()
    rng = np.random.default_rng(1)
    rows: dict[str, list] = {f"{who}_{kind}": [] for who in ("ours", "baseline") for kind in ("free", "box")}
    failed: dict[str, int] = dict.fromkeys(rows, 0)
    done = 0
    while done < args.queries:
        T = kin.fk(p.home)
        T[:3, 3] += rng.uniform([-0.15, -0.25, -0.3], [0.25, 0.25, 0.1])
        res = kin.ik(T, p.home)
        checker = p.collision()
        checker.add_table(0.0)
        if not res.success or checker.in_collision(res.q):
            continue
        for kind in ("free", "box"):
            if kind == "box":
                _block_straight_line(checker, kin, p.home, res.q)
            order = ("ours", "baseline") if done % 2 == 0 else ("baseline", "ours")  # interleaved, alternating
            for who in order:
                fn = plan_joint_path if who == "ours" else baseline_plan
                r = run_one(fn, checker, p.home, res.q, done)
                if r is None:
                    failed[f"{who}_{kind}"] += 1
                else:
                    rows[f"{who}_{kind}"].append(r)
        done += 1
    result = {"date": str(date.today()), "cpus": os.cpu_count(), "queries": args.queries, "without_a_path": failed}
    result.update({k: stats(v) for k, v in rows.items()})
    print(json.dumps(result, indent=2))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()

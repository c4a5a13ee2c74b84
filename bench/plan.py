"""Approach planning benchmark: FR3 from home to random free goals, straight (the fast path, no OMPL) and with a 3 cm
box blocking the straight segment (OMPL RRTConnect + shortcutting + dense re-check), then toppra; medians and maxima.

    python bench/plan.py [--queries 10] [--out FILE.json]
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_plan import _block_straight_line

from qdgrasp.platforms import first_platform, load_platform
from qdgrasp.skills.grasp.plan import PlanningError, plan_joint_path, time_parameterize


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", help="default: the first discovered platform")
    ap.add_argument("--queries", type=int, default=10)
    ap.add_argument("--out")
    args = ap.parse_args()
    p = load_platform(args.platform or first_platform())
    kin = p.kinematics()
    rng = np.random.default_rng(1)
    rows: dict[str, list] = {"free": [], "box": []}
    failed = []
    while len(rows["box"]) + len(failed) < args.queries:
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
            t0 = time.perf_counter()
            try:
                path = plan_joint_path(checker, p.home, res.q, seed=len(rows[kind]))
            except PlanningError:
                failed.append(time.perf_counter() - t0)
                continue
            t1 = time.perf_counter()
            traj = time_parameterize(path, p.limits)
            t2 = time.perf_counter()
            length = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)) / np.linalg.norm(res.q - p.home)
            rows[kind].append((t1 - t0, t2 - t1, len(path), length, traj.duration))
    result = {"date": str(date.today()), "cpus": os.cpu_count(), "box_queries_without_a_path_s": failed}
    for kind, r in rows.items():
        r = np.array(r)
        names = ("plan_s", "toppra_s", "waypoints", "length_ratio", "duration_s")
        result[kind] = {
            "queries": len(r),
            "median": dict(zip(names, np.median(r, axis=0).tolist(), strict=True)),
            "max": dict(zip(names, r.max(axis=0).tolist(), strict=True)),
        }
    print(json.dumps(result, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""QD benchmark: successful cells vs evaluations for ME-scs, ME-rand and random sampling at equal budget, wall time
to 100 successful cells, and evaluations/s per core against the raw pybullet stepping rate of the same scene.

    python bench/qd.py [--platform fr3] [--object mug] [--budget 20000] [--workers 2] [--encoding compact|published]
                       [--out docs/bench/qd] [--checkpoints runs/qd]

Each algorithm checkpoints into ``--checkpoints`` and resumes from there: a stopped run continues where it was, and
a finished one extends to a larger ``--budget``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from datetime import date
from pathlib import Path

import numpy as np
import pybullet as pb

from qdgrasp.platforms import first_platform
from qdgrasp.skills.grasp.plot import plot_history
from qdgrasp.skills.grasp.train.evaluate import Evaluator
from qdgrasp.skills.grasp.train.genome import ENCODINGS
from qdgrasp.skills.grasp.train.search import ALGORITHMS, TrainConfig, print_progress, train
from qdgrasp.skills.grasp.train.workers import worker_setup


def per_core_rates(platform: str, obj: str, encoding: str, n: int = 200) -> dict:
    """One process set up as a worker (``worker_setup``: nice 10, one numba thread), so the limit and the rate are
    measured alike: raw steps/s of the grasp world at rest (measured first: a world left with the gripper commanded
    shut by the last episode steps slower), then evaluations/s on random genomes, after one to load the kernels."""
    ev = Evaluator(platform, obj, encoding=encoding)
    state = ev.world.save()
    t0 = time.perf_counter()
    for _ in range(5000):
        pb.stepSimulation(physicsClientId=ev.world.client)
    raw = 5000 / (time.perf_counter() - t0)
    ev.world.restore(state)
    rng = np.random.default_rng(0)
    genomes = ev.space.random(rng, n)
    ev.evaluate(genomes[0])
    t0 = time.perf_counter()
    results = [ev.evaluate(g) for g in genomes]
    dt = time.perf_counter() - t0
    executed = [r for r in results if r.reason != "unreachable"]
    ev.close()
    return {
        "evals_per_s_per_core": n / dt,
        "raw_steps_per_s": raw,
        "executed_fraction": len(executed) / n,
        "random_success_rate": sum(r.success for r in results) / n,
    }


def _in_worker(fn, *args):
    """``fn(*args)`` in a fresh process set up like an evaluation worker (this one keeps its priority)."""
    with mp.get_context("spawn").Pool(1, initializer=worker_setup) as pool:
        return pool.apply(fn, args)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", help="default: the first discovered platform")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--budget", type=int, default=20000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--encoding", default="compact", choices=ENCODINGS)
    ap.add_argument("--out", default="docs/bench/qd")
    ap.add_argument("--checkpoints", default="runs/qd", help="where each algorithm's checkpoint lives")
    args = ap.parse_args()
    args.platform = args.platform or first_platform()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "date": str(date.today()),
        "cpus": os.cpu_count(),
        "platform": args.platform,
        "object": args.object,
        "budget": args.budget,
        "workers": args.workers,
        "encoding": args.encoding,
        **_in_worker(per_core_rates, args.platform, args.object, args.encoding),
    }
    histories = {}
    stem = f"{args.platform}_{args.object}" + ("" if args.encoding == "compact" else f"_{args.encoding}")
    path = out / f"{stem}.json"
    for algo in ALGORITHMS:
        r = train(
            TrainConfig(
                args.platform,
                args.object,
                args.budget,
                algo,
                seed=args.seed,
                workers=args.workers,
                encoding=args.encoding,
                checkpoint=str(Path(args.checkpoints) / f"{stem}_{algo}_seed{args.seed}.ckpt"),
            ),
            resume=True,
            progress=print_progress,
        )
        print()
        h = np.array(r.history)
        histories[algo] = r.history
        to100 = h[h[:, 1] >= 100]
        result[algo] = {
            "successful_cells": int(r.archive.n_success),
            "filled_cells": len(r.archive.cells),
            "wall_s": float(h[-1, 3]),
            "evals_per_s": float(h[-1, 0] / h[-1, 3]),
            "evals_to_100_cells": int(to100[0, 0]) if len(to100) else None,
            "wall_s_to_100_cells": float(to100[0, 3]) if len(to100) else None,
        }
        path.write_text(json.dumps({**result, "history": histories}, indent=2))  # what is done survives a stop
    best_other = max(result["me-rand"]["successful_cells"], result["random"]["successful_cells"], 1)
    result["me_scs_over_next"] = result["me-scs"]["successful_cells"] / best_other
    result["history"] = histories
    plot_history(
        histories,
        out / f"{stem}_cells.png",
        f"{args.platform}/{args.object} ({args.encoding} genome): successful cells vs evaluations",
    )
    path.write_text(json.dumps(result, indent=2))
    print(json.dumps({k: v for k, v in result.items() if k != "history"}, indent=2))


if __name__ == "__main__":
    main()

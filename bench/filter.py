"""Filter benchmark: the paper's full translation grid (2,500 positions x 5 trajectories) through the batched
feasibility filter, and the same pairs through the per-waypoint reference in the same run: seconds, speed-up,
verdict agreement and the reasons for rejection.

    python bench/filter.py [--platform fr3] [--object mug] [--grid 50] [--reference-sample 2500] [--repeat 3]
                           [--out FILE.json]

``--reference-sample N`` runs the reference on N random pairs only (0: all) and scales its time to the grid. Both
timings are the best of ``--repeat`` runs (this machine's timings vary by 10-15 % from run to run).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import time
from datetime import date
from pathlib import Path

import numpy as np

from qdgrasp.platforms import load_platform
from qdgrasp.skills.grasp.experiment import grid_filter, grid_pairs
from qdgrasp.skills.grasp.repertoire import Repertoire


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", default="fr3")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--grid", type=int, default=50)
    ap.add_argument("--trajectories", type=int, default=5)
    ap.add_argument("--reference-sample", type=int, default=2500)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    args = ap.parse_args()
    platform = load_platform(args.platform)
    rep = Repertoire.load(platform.folder / "repertoires" / f"{args.object}.npz", platform=args.platform)
    rng = np.random.default_rng(args.seed)
    picks = rng.choice(len(rep), size=min(args.trajectories, len(rep)), replace=False)
    filt = grid_filter(platform)
    filt.filter_batch(*_pairs_args(grid_pairs(rep, "translation", 2, 0.0, picks)))  # compile the IK kernels

    t_batch = t_ref = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        pairs = grid_pairs(rep, "translation", args.grid, 0.0, picks)
        batch = filt.filter_batch(*_pairs_args(pairs))
        t_batch = min(t_batch, time.perf_counter() - t0)
    n = len(batch)
    sample = np.arange(n) if args.reference_sample <= 0 else rng.choice(n, min(n, args.reference_sample), False)
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        ref = [filt.filter_reference(pairs.trajectories[i], pairs.closing[i], pairs.synergies[i]) for i in sample]
        t_ref = min(t_ref, (time.perf_counter() - t0) * n / len(sample))
    agree = np.mean([batch[i].feasible == r.feasible for i, r in zip(sample, ref, strict=True)])
    result = {
        "date": str(date.today()),
        "cpus": os.cpu_count(),
        "platform": args.platform,
        "object": args.object,
        "pairs": n,
        "feasible_fraction": float(np.mean([v.feasible for v in batch])),
        "rejections": dict(collections.Counter(v.check for v in batch if not v.feasible)),
        "batched_s": t_batch,
        "reference_s": t_ref,
        "reference_pairs_run": len(sample),
        "repeat": args.repeat,
        "speedup": t_ref / t_batch,
        "agreement": float(agree),
    }
    print(json.dumps(result, indent=2))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2))


def _pairs_args(pairs):
    return pairs.trajectories, pairs.closing, pairs.synergies


if __name__ == "__main__":
    main()

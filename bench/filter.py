"""Filter benchmark: the paper's translation grid (2,500 positions x 5 trajectories, paper frame: base = (y, -x, z))
and a rotated grid (the same positions, each with a random yaw and a tilt up to 30 degrees) through the batched
feasibility filter, per platform; in the same run the per-waypoint reference (``filter_reference``, which shares the
filter's IK) and the independent reference (tests/filter_oracle.py: placo IK, its own seeds and graph search, every
path replayed through the project's checks): seconds, agreement, false accepts, false rejects.

    python bench/filter.py [--platforms fr3,ur5_sih] [--kinds translation,random_rotation] [--grid 50]
                           [--reference-sample 500] [--independent-sample 300] [--repeat 3] [--out FILE.json]

The references run on random samples of the pairs (``filter_reference``'s time is scaled to the grid). A false
accept is a pair whose path from the filter fails the project's checks (limits, jumps, FK of the full model,
exhaustive collision): every accepted path of the sample is re-checked. A false reject is a pair the filter rejects
although the independent reference found a path that passes those checks.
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

from qdgrasp.platforms import available, load_platform, with_repertoires
from qdgrasp.skills.grasp.experiment import FRAME_NOTE, grid_filter, grid_pairs
from qdgrasp.skills.grasp.feasibility import FilterConfig
from qdgrasp.skills.grasp.repertoire import Repertoire

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from filter_oracle import compare


def bench(name: str, kind: str, args) -> dict:
    platform = load_platform(name)
    rep = Repertoire.load(platform.folder / "repertoires" / f"{args.object}.npz", platform=name)
    rng = np.random.default_rng(args.seed)
    picks = rng.choice(len(rep), size=min(args.trajectories, len(rep)), replace=False)
    filt = grid_filter(platform)
    fast = grid_filter(platform, FilterConfig(search=False))
    warm = grid_pairs(rep, kind, 4, 0.0, picks, platform.T_W_B)
    filt.filter_batch(warm.trajectories, warm.closing, warm.synergies)  # compile the IK kernels

    t_batch = t_fast = t_ref = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        pairs = grid_pairs(rep, kind, args.grid, 0.0, picks, platform.T_W_B, seed=args.seed)
        batch = filt.filter_batch(pairs.trajectories, pairs.closing, pairs.synergies)
        t_batch = min(t_batch, time.perf_counter() - t0)
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        pairs = grid_pairs(rep, kind, args.grid, 0.0, picks, platform.T_W_B, seed=args.seed)
        one_branch = fast.filter_batch(pairs.trajectories, pairs.closing, pairs.synergies)
        t_fast = min(t_fast, time.perf_counter() - t0)
    n = len(batch)
    sample = rng.choice(n, min(n, args.reference_sample), replace=False)
    t0 = time.perf_counter()
    ref = [filt.filter_reference(pairs.trajectories[i], pairs.closing[i], pairs.synergies[i]) for i in sample]
    t_ref = (time.perf_counter() - t0) * n / len(sample)
    ind_sample = rng.choice(n, min(n, args.independent_sample), replace=False)
    t0 = time.perf_counter()
    ind = compare(filt, pairs.trajectories, pairs.closing, pairs.synergies, ind_sample, verdicts=batch)
    t_ind = time.perf_counter() - t0
    m = len(ind_sample)
    result = {
        "platform": name,
        "kind": kind,
        "pairs": n,
        "feasible_fraction": float(np.mean([v.feasible for v in batch])),
        "feasible_fraction_one_branch": float(np.mean([v.feasible for v in one_branch])),
        "batched_s": t_batch,
        "one_branch_s": t_fast,
        "filter_reference_s_scaled": t_ref,
        "agreement_filter_reference": float(
            np.mean([batch[i].feasible == r.feasible for i, r in zip(sample, ref, strict=True)])
        ),
        "filter_reference_pairs": len(sample),
        "independent_pairs": m,
        "independent_s": t_ind,
        "agreement_independent": ind["agree"] / m,
        "false_accepts": len(ind["false_accepts"]),
        "false_rejects": len(ind["false_rejects"]),
        "false_reject_rate": len(ind["false_rejects"]) / m,
        "reference_misses": len(ind["reference_misses"]),
        "reference_errors": len(ind["reference_errors"]),
        "examples": {k: ind[k][:5] for k in ("false_accepts", "false_rejects", "reference_errors")},
    }
    print(
        f"| {name} | {kind} | {n} | {t_batch:.2f} s | {t_fast:.2f} s | {t_ref:.1f} s | "
        f"{100 * result['feasible_fraction']:.1f} % ({100 * result['feasible_fraction_one_branch']:.1f} %) | "
        f"{100 * result['agreement_filter_reference']:.2f} % | {m} | {100 * result['agreement_independent']:.2f} % | "
        f"{result['false_accepts']} | {result['false_rejects']} ({100 * result['false_reject_rate']:.2f} %) | "
        f"{result['reference_misses']} |",
        flush=True,
    )
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", help="comma-separated (default: every discovered one with a repertoire of --object)")
    ap.add_argument("--kinds", default="translation,random_rotation")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--grid", type=int, default=50)
    ap.add_argument("--trajectories", type=int, default=5)
    ap.add_argument("--reference-sample", type=int, default=500)
    ap.add_argument("--independent-sample", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    args = ap.parse_args()
    has = with_repertoires(args.object)
    args.platforms = args.platforms or ",".join(n for n in available() if has(load_platform(n)))
    print(
        f"filter benchmark {date.today()}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; {FRAME_NOTE}"
    )
    print(
        "| platform | grid | pairs | filter (search) | one branch only | filter_reference (scaled) | feasible (one "
        "branch) | agreement with filter_reference | independent sample | agreement | false accepts | "
        "false rejects | reference misses |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = [bench(p, k, args) for p in args.platforms.split(",") for k in args.kinds.split(",")]
    out = {"date": str(date.today()), "cpus": os.cpu_count(), "load_end": os.getloadavg()[0], "frame": FRAME_NOTE}
    out["rows"] = rows
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

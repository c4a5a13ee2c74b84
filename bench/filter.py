"""Filter benchmark: the paper's translation grid (2,500 positions x 5 trajectories, paper frame: base = (y, -x, z))
and a rotated grid (the same positions, each with a random yaw and a tilt up to 30 degrees) through the batched
feasibility filter, per platform: seconds (wall and CPU) with the branch search and with one branch only, measured
alternately in the same process; then the verdicts against the independent reference (tests/filter_oracle.py:
placo IK, its own seeds and graph search, every path replayed through the project's checks), on stratified samples.

    python bench/filter.py [--platforms fr3,ur5_sih] [--kinds translation,random_rotation] [--grid 50]
                           [--independent-sample 500] [--reference-sample 0] [--repeat 3] [--out FILE.json]

Strata (``filter_oracle.stratified``): of the pairs the filter accepts, ``--independent-sample`` are replayed (a
false accept is a path that fails the checks: limits, jumps, FK of the full model, exhaustive collision); the pairs
it rejects with a waypoint beyond the sound reach bound are certainly infeasible; of the other rejected pairs,
``--independent-sample`` get the independent reference (a false reject is a reference path that replays). Rates are
weighted by the strata sizes. ``--reference-sample``: pairs also run through ``filter_reference`` (the one-waypoint-
at-a-time version sharing the filter's IK; its time scaled to the grid).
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
from filter_oracle import stratified


def _timed(filt, rep, kind, args, picks, T_W_B):
    t0, c0 = time.perf_counter(), time.process_time()
    pairs = grid_pairs(rep, kind, args.grid, 0.0, picks, T_W_B, seed=args.seed)
    verdicts = filt.filter_batch(pairs.trajectories, pairs.closing, pairs.synergies)
    return time.perf_counter() - t0, time.process_time() - c0, pairs, verdicts


def bench(name: str, kind: str, args) -> dict:
    platform = load_platform(name)
    rep = Repertoire.load(platform.folder / "repertoires" / f"{args.object}.npz", platform=name)
    rng = np.random.default_rng(args.seed)
    picks = rng.choice(len(rep), size=min(args.trajectories, len(rep)), replace=False)
    filt = grid_filter(platform)
    fast = grid_filter(platform, FilterConfig(search=False))
    warm = grid_pairs(rep, kind, 4, 0.0, picks, platform.T_W_B)
    filt.filter_batch(warm.trajectories, warm.closing, warm.synergies)  # compile the IK kernels
    load = os.getloadavg()[0]
    t = {"search": [], "one_branch": []}
    for _ in range(args.repeat):  # alternately, so both see the same load
        for key, f in (("search", filt), ("one_branch", fast)):
            wall, cpu, pairs, verdicts = _timed(f, rep, kind, args, picks, platform.T_W_B)
            t[key].append((wall, cpu))
            if key == "search":
                batch = verdicts
            else:
                one_branch = verdicts
    n = len(batch)
    result = {
        "platform": name,
        "kind": kind,
        "pairs": n,
        "load_start": load,
        "load_end": os.getloadavg()[0],
        "feasible_fraction": float(np.mean([v.feasible for v in batch])),
        "feasible_fraction_one_branch": float(np.mean([v.feasible for v in one_branch])),
        "batched_s": min(w for w, _ in t["search"]),  # the filter as shipped: with the branch search
        "batched_cpu_s": min(c for _, c in t["search"]),
        "one_branch_s": min(w for w, _ in t["one_branch"]),
        "one_branch_cpu_s": min(c for _, c in t["one_branch"]),
        "filter_reference_s_scaled": None,
    }
    if args.reference_sample:
        sample = rng.choice(n, min(n, args.reference_sample), replace=False)
        t0 = time.perf_counter()
        ref = [filt.filter_reference(pairs.trajectories[i], pairs.closing[i], pairs.synergies[i]) for i in sample]
        result["filter_reference_s_scaled"] = (time.perf_counter() - t0) * n / len(sample)
        result["filter_reference_pairs"] = len(sample)
        result["agreement_filter_reference"] = float(
            np.mean([batch[i].feasible == r.feasible for i, r in zip(sample, ref, strict=True)])
        )
    ind = {}
    if args.independent_sample:
        t0 = time.perf_counter()
        ind = stratified(
            filt, pairs.trajectories, pairs.closing, pairs.synergies, batch, args.independent_sample, args.seed
        )
        ind["seconds"] = time.perf_counter() - t0
        result["independent"] = ind
        result["agreement_independent"] = ind["agreement"]
    print(
        f"| {name} | {kind} | {n} | {result['batched_s']:.2f} s ({result['batched_cpu_s']:.2f}) | "
        f"{result['one_branch_s']:.2f} s ({result['one_branch_cpu_s']:.2f}) | "
        f"{100 * result['feasible_fraction']:.1f} % ({100 * result['feasible_fraction_one_branch']:.1f} %) | "
        + (
            f"{ind['accepted_sample']} / {ind['accepted']} | {len(ind['false_accepts'])} | "
            f"{ind['certainly_out_of_reach']} | {ind['rejected_sample']} / {ind['rejected_other']} | "
            f"{len(ind['false_rejects'])} ({100 * ind['false_reject_rate']:.2f} %) | {100 * ind['agreement']:.2f} % | "
            f"{len(ind['reference_errors'])} |"
            if ind
            else "| | | | | | |"
        )
        + f" {load:.1f} → {result['load_end']:.1f} |",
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
    ap.add_argument("--reference-sample", type=int, default=0, help="pairs also run through filter_reference")
    ap.add_argument(
        "--independent-sample", type=int, default=500, help="per stratum: accepted pairs replayed, rejected pairs"
    )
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
        "| platform | grid | pairs | search: wall (CPU) | one branch: wall (CPU) | feasible (one branch) | accepted "
        "replayed | false accepts | certainly out of reach | rejected given to the reference | false rejects "
        "(weighted) | agreement (weighted) | reference errors | load |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    out = {"date": str(date.today()), "cpus": os.cpu_count(), "frame": FRAME_NOTE, "args": vars(args), "rows": []}
    for p in args.platforms.split(","):
        for k in args.kinds.split(","):
            out["rows"].append(bench(p, k, args))
            out["load_end"] = os.getloadavg()[0]
            if args.out:  # after every row: a long run stopped early keeps what it measured
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
                Path(args.out).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

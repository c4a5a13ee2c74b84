"""Filter benchmark: the paper's translation grid (2,500 positions x 5 trajectories, paper frame: base = (y, -x, z))
and a rotated grid (the same positions, each with a random yaw and a tilt up to 30 degrees) through the batched
feasibility filter, per platform: seconds (wall and CPU) with the branch search and with one branch only, measured
alternately in the same process; then the verdicts against the independent reference (tests/filter_oracle.py:
placo IK, its own seeds and graph search, every path replayed through the project's checks), on stratified samples.

    python bench/filter.py [--platforms fr3,ur5_sih] [--kinds translation,random_rotation] [--grid 50]
                           [--independent-sample 500] [--reference-sample 0] [--repeat 3] [--out FILE.json]
    python bench/filter.py --kinds none --mission-runs 20      # the mission Filter stage alone
    python bench/filter.py --independent-sample 0 --baseline OLD.py  # against an earlier feasibility.py

``--baseline``: a feasibility module of an earlier version (``git show REV:skills/grasp/feasibility.py > OLD.py``),
run alternately with the filter as it is on the same grid: its seconds, and whether every verdict (feasibility,
check, waypoint, reason, joint path) is identical.

Strata (``filter_oracle.stratified``): of the pairs the filter accepts, ``--independent-sample`` are replayed (a
false accept is a path that fails the checks: limits, jumps, FK of the full model, exhaustive collision); the pairs
it rejects with a waypoint beyond the sound reach bound are certainly infeasible; of the other rejected pairs,
``--independent-sample`` get the independent reference (a false reject is a reference path that replays). Rates are
weighted by the strata sizes. ``--reference-sample``: pairs also run through ``filter_reference`` (the one-waypoint-
at-a-time version sharing the filter's IK; its time scaled to the grid).

``--mission-runs``: the mission Filter stage's own work (``find_candidates``: the mug in the scene, 8 pose hypotheses
~1 cm / 3 deg apart around a random reachable pose, from the home configuration), wall and CPU seconds, beside the
same stage checking every feasible trajectory under every hypothesis one hypothesis at a time (how it ran before),
alternately in the same process; both must hand planning the same candidates.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

from qdgrasp.platforms import available, load_platform, with_repertoires
from qdgrasp.skills.grasp.experiment import FRAME_NOTE, grid_filter, grid_pairs
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter, FilterConfig
from qdgrasp.skills.grasp.feasible import NoFeasibleTrajectory, adapt_to_hypotheses, feasible_at, find_candidates
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.scene import OBJECT, collision_scene
from qdgrasp.skills.grasp.select import rank

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from filter_oracle import stratified


def verdict_digest(verdicts, paths: bool = True) -> str:
    """A digest of every verdict (feasibility, check, waypoint, joint path to 1e-9 rad): equal digests, the same
    verdicts, so a faster filter can be checked against a recorded run."""
    h = hashlib.sha256()
    for v in verdicts:
        h.update(f"{v.feasible}|{v.check}|{v.waypoint}|".encode())
        if paths and v.q is not None:
            h.update(np.round(v.q, 9).tobytes())
    return h.hexdigest()


def _same(a, b) -> bool:
    if (a.feasible, a.check, a.waypoint, a.reason, a.closing) != (b.feasible, b.check, b.waypoint, b.reason, b.closing):
        return False
    return (a.q is None) == (b.q is None) and (
        a.q is None or (np.array_equal(a.q, b.q) and np.array_equal(a.waypoints, b.waypoints))
    )


def _baseline_filter(path: str, platform):
    """The filter of an earlier feasibility module (a file), in the experiment's scene."""
    spec = importlib.util.spec_from_file_location("baseline_feasibility", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module.FeasibilityFilter(platform, collision_scene(platform, 0.0))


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
    runs = [("search", filt), ("one_branch", fast)]
    if args.baseline:
        runs.append(("baseline", _baseline_filter(args.baseline, platform)))
    for _, f in runs:
        f.filter_batch(warm.trajectories, warm.closing, warm.synergies)  # compile the IK kernels
    load = os.getloadavg()[0]
    t = {key: [] for key, _ in runs}
    for _ in range(args.repeat):  # alternately, so all see the same load
        for key, f in runs:
            wall, cpu, pairs, verdicts = _timed(f, rep, kind, args, picks, platform.T_W_B)
            t[key].append((wall, cpu))
            if key == "search":
                batch = verdicts
            elif key == "one_branch":
                one_branch = verdicts
            else:
                baseline = verdicts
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
        "verdicts_sha256": verdict_digest(batch),  # another run's verdicts identical iff the digests are
        "verdicts_sha256_no_paths": verdict_digest(batch, paths=False),
        "feasible_bits": "".join("1" if v.feasible else "0" for v in batch),
    }
    if args.baseline:
        result["baseline"] = {
            "module": args.baseline,
            "wall_s": min(w for w, _ in t["baseline"]),
            "cpu_s": min(c for _, c in t["baseline"]),
            "runs": t["baseline"],
            "search_runs": t["search"],
            "differing_verdicts": sum(not _same(a, b) for a, b in zip(batch, baseline, strict=True)),
        }
        b = result["baseline"]
        print(
            f"  {name} {kind}: baseline {b['wall_s']:.2f} s ({b['cpu_s']:.2f} CPU), now {result['batched_s']:.2f} s "
            f"({result['batched_cpu_s']:.2f} CPU): {b['cpu_s'] / result['batched_cpu_s']:.2f}x CPU, "
            f"{b['differing_verdicts']} of {n} verdicts differ",
            flush=True,
        )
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


def _hypotheses(rep, rng) -> np.ndarray:
    """8 pose hypotheses, best first: a pose up to 0.15 m from the training pose, then 7 around it (~1 cm, ~3 deg)."""
    base = rep.T_W_Osim.copy()
    base[:2, 3] += rng.uniform(-0.15, 0.15, 2)
    out = [base]
    for _ in range(7):
        a = np.deg2rad(rng.normal(0, 3))
        T = base.copy()
        T[:3, :3] = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ base[:3, :3]
        T[:2, 3] += rng.normal(0, 0.01, 2)
        out.append(T)
    return np.array(out)


def _every_hypothesis(platform, rep, adapted, keep=10) -> list[int]:
    """The stage as it ran before: the best hypothesis (search if fewer than ``keep``), then every feasible
    trajectory under each other hypothesis, one hypothesis at a time; the ranking's first ``keep``."""
    checker = collision_scene(platform, 0.0, rep.object, adapted.best)
    fast = FeasibilityFilter(platform, checker, object_body=OBJECT, cfg=FilterConfig(search=False))
    best = feasible_at(fast, rep, adapted.hypothesis(0), q_seed=platform.home)[0]
    rejected = [adapted.indices[j] for j, v in enumerate(best) if not v.feasible]
    F = np.zeros((len(adapted), len(rep)), bool)
    F[0, list(adapted.indices)] = [v.feasible for v in best]
    if F[0].sum() < keep and rejected:
        search = FeasibilityFilter(platform, checker, object_body=OBJECT)
        found = feasible_at(search, rep, adapted.hypothesis(0), rejected, q_seed=platform.home)[0]
        F[0, rejected] = [v.feasible for v in found]
    alive = [int(k) for k in np.flatnonzero(F[0])]
    for h in range(1, len(adapted)):
        vs = feasible_at(fast, rep, adapted.hypothesis(h), alive, q_seed=platform.home)[0]
        F[h, alive] = [v.feasible for v in vs]
    return rank(rep, F, "quality", k=keep) if F[0].any() else []


def mission_stage(name: str, args) -> dict:
    platform = load_platform(name)
    rep = Repertoire.load(platform.folder / "repertoires" / f"{args.object}.npz", platform=name)
    rng = np.random.default_rng(args.seed)
    sets = [adapt_to_hypotheses(rep, _hypotheses(rep, rng)) for _ in range(args.mission_runs + 1)]
    find_candidates(platform, rep, sets[0], platform.home)  # compile, build the mesh's BVH
    load = os.getloadavg()[0]
    t: dict[str, list] = {"stage": [], "every_hypothesis": []}
    same = 0
    for adapted in sets[1:]:
        for key in t:  # alternately, so both see the same load
            t0, c0 = time.perf_counter(), time.process_time()
            if key == "stage":
                try:
                    got = [c.index for c in find_candidates(platform, rep, adapted, platform.home).items]
                except NoFeasibleTrajectory:
                    got = []
            else:
                ref = _every_hypothesis(platform, rep, adapted)
            t[key].append((time.perf_counter() - t0, time.process_time() - c0))
        same += got == ref
    med = {k: (float(np.median([w for w, _ in v])), float(np.median([c for _, c in v]))) for k, v in t.items()}
    row = {
        "platform": name,
        "runs": args.mission_runs,
        "stage_wall_s_median": med["stage"][0],
        "stage_cpu_s_median": med["stage"][1],
        "every_hypothesis_wall_s_median": med["every_hypothesis"][0],
        "every_hypothesis_cpu_s_median": med["every_hypothesis"][1],
        "same_candidates": same,
        "load_start": load,
        "load_end": os.getloadavg()[0],
    }
    print(
        f"| {name} | {args.mission_runs} | {med['stage'][0]:.3f} s ({med['stage'][1]:.3f}) | "
        f"{med['every_hypothesis'][0]:.3f} s ({med['every_hypothesis'][1]:.3f}) | "
        f"{med['every_hypothesis'][1] / med['stage'][1]:.2f}x | {same} of {args.mission_runs} | "
        f"{load:.1f} → {row['load_end']:.1f} |",
        flush=True,
    )
    return row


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
    ap.add_argument("--mission-runs", type=int, default=0, help="hypothesis sets for the mission Filter stage")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--baseline", help="an earlier feasibility.py, run alternately; its verdicts compared")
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
    if args.mission_runs:
        print(
            "| platform | hypothesis sets | stage: wall (CPU) median | every hypothesis: wall (CPU) | CPU ratio | "
            "same candidates | load |\n|---|---|---|---|---|---|---|"
        )
        out["mission"] = [mission_stage(p, args) for p in args.platforms.split(",")]
        if args.out:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text(json.dumps(out, indent=2))
    for p in args.platforms.split(","):
        for k in [k for k in args.kinds.split(",") if k != "none"]:
            out["rows"].append(bench(p, k, args))
            out["load_end"] = os.getloadavg()[0]
            if args.out:  # after every row: a long run stopped early keeps what it measured
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
                Path(args.out).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

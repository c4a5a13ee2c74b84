"""What one QD evaluation costs, before and after the cost fixes, measured interleaved in the same run.

    python bench/qd_cost.py [--platform fr3] [--object mug] [--agree 200] [--rounds 4] [--chunk 50]
                            [--cells-budget 400] [--cells-repeats 2] [--out FILE.json]

"before" is the evaluation as it was: numba's default thread count for the IK kernel (one per core) and the episode
of ``qd_episode_before.py`` (a frozen copy); "after" is what the workers do now (``worker_setup``: one numba thread;
the episode stops once the object lies on the table out of the hand, and repeats no motor command). Both run at the
workers' niceness (10).

1. Agreement: ``--agree`` genomes (half random, half mutations of random successes) evaluated both ways: how many
   get the same success, descriptor, quality and reason, and the same again by a second "before" evaluator fed the
   genomes in reverse order (an episode's outcome can depend on the one before it in the same world).
2. Per core, one process: raw steps/s at rest, then ``--rounds`` x ``--chunk`` random genomes alternately before and
   after: evaluations/s, simulated steps per evaluation and steps/s inside episodes.
3. Two cores, the LocalPool: ME-scs to ``--cells-budget`` evaluations before, after, before, after: successful cells
   per minute. The load average is recorded before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import platform as host
import time
from datetime import date
from pathlib import Path

import numba
import numpy as np
import pybullet as pb
from qd_episode_before import GraspEpisode as EpisodeBefore

from qdgrasp.platforms import first_platform
from qdgrasp.skills.grasp.train import search, workers
from qdgrasp.skills.grasp.train.evaluate import Evaluator
from qdgrasp.skills.grasp.train.search import TrainConfig, mutate, train

CORES = os.cpu_count() or 1


def _before() -> None:
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def _after() -> None:
    numba.set_num_threads(1)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return host.processor()


def _evaluator(platform: str, obj: str, before: bool, **scene) -> Evaluator:
    ev = Evaluator(platform, obj, **scene)
    if before:
        ev.episode = EpisodeBefore(ev.world, ev.obj.name)
    return ev


class _Counted:
    """An Evaluator whose world counts its steps and the time spent in them."""

    def __init__(self, platform: str, obj: str, before: bool):
        self.ev = _evaluator(platform, obj, before)
        self.steps, self.step_s = 0, 0.0
        world, step = self.ev.world, self.ev.world.step

        def counted(n: int = 1) -> None:
            t0 = time.perf_counter()
            step(n)
            self.step_s += time.perf_counter() - t0
            self.steps += n

        world.step = counted


def _key(r) -> tuple:
    d = None if r.descriptor is None else tuple(r.descriptor)
    return r.success, d, r.quality, r.reason


def _same(xs, ys) -> dict:
    names = ("success", "descriptor", "quality", "reason")
    return {n: sum(_key(x)[i] == _key(y)[i] for x, y in zip(xs, ys, strict=True)) for i, n in enumerate(names)}


def agreement(platform: str, obj: str, n: int, seed: int = 0) -> dict:
    """The same genomes before and after, and each version against itself fed the genomes in reverse order."""
    old = _evaluator(platform, obj, True)
    rng = np.random.default_rng(seed)
    genomes = list(old.space.random(rng, n // 2))
    wins = [g for g in genomes if old.evaluate(g).success]
    while not wins:  # mutations need a parent: draw until one succeeds
        g = old.space.random(rng, 1)[0]
        wins += [g] if old.evaluate(g).success else []
    parents = np.array([wins[i % len(wins)] for i in range(n - len(genomes))])
    genomes = np.array(genomes + list(mutate(parents, rng, 0.5, 0.3)))
    results = {}
    for name, before in (("before", True), ("after", False)):
        (_before if before else _after)()
        for order in ("forward", "reverse"):
            ev = old if name == "before" and order == "forward" else _evaluator(platform, obj, before)
            if before:  # one genome after the other, as the old pool did within a worker
                seq = genomes if order == "forward" else genomes[::-1]
                out = [ev.evaluate(g) for g in seq]
                results[name, order] = out if order == "forward" else out[::-1]
            else:  # as the workers do now: chunks from a fresh world, here dealt in reverse (another worker count)
                tasks = workers.chunks(genomes)
                done = {
                    i: workers.evaluate_chunk(ev, tasks[i])
                    for i in (range(len(tasks))[:: 1 if order == "forward" else -1])
                }
                results[name, order] = [e for i in range(len(tasks)) for e in done[i]]
            ev.close()
    bf, af = results["before", "forward"], results["after", "forward"]
    return {
        "genomes": n,
        "successes_before": sum(r.success for r in bf),
        "successes_after": sum(r.success for r in af),
        "before_vs_after": _same(bf, af),
        "before_vs_itself_reversed": _same(bf, results["before", "reverse"]),
        "after_vs_itself_chunks_reversed": _same(af, results["after", "reverse"]),
        "reasons_before_to_after": sorted(
            {f"{x.reason} -> {y.reason}" for x, y in zip(bf, af, strict=True) if x.reason != y.reason}
        ),
    }


def per_core(platform: str, obj: str, rounds: int, chunk: int) -> dict:
    runs = {"before": _Counted(platform, obj, True), "after": _Counted(platform, obj, False)}
    c = runs["before"].ev.world.client  # raw stepping with the old episode's world: its episodes do not reload
    state = pb.saveState(physicsClientId=c)
    t0 = time.perf_counter()
    for _ in range(3000):
        pb.stepSimulation(physicsClientId=c)
    raw = 3000 / (time.perf_counter() - t0)
    pb.restoreState(state, physicsClientId=c)
    rng = np.random.default_rng(0)
    genomes = runs["after"].ev.space.random(rng, rounds * chunk)
    for r in runs.values():  # compile the kernels and warm the caches first
        r.ev.evaluate(genomes[0])
        r.steps, r.step_s = 0, 0.0
    wall = {k: 0.0 for k in runs}
    for i in range(rounds):
        for k, r in runs.items():
            (_before if k == "before" else _after)()
            part = genomes[i * chunk : (i + 1) * chunk]
            t0 = time.perf_counter()
            if k == "before":
                for g in part:
                    r.ev.evaluate(g)
            else:  # what a worker does, fresh world per chunk included
                for task in workers.chunks(part):
                    workers.evaluate_chunk(r.ev, task)
            wall[k] += time.perf_counter() - t0
    n = rounds * chunk
    out = {"raw_steps_per_s_at_rest": raw, "genomes": n}
    for k, r in runs.items():
        out[k] = {
            "evals_per_s": n / wall[k],
            "steps_per_eval": r.steps / n,
            "steps_per_s_in_episodes": r.steps / max(r.step_s, 1e-9),
            "share_of_time_stepping": r.step_s / wall[k],
        }
        r.ev.close()
    return out


class _BeforePool(workers.LocalPool):
    """The LocalPool as it was: workers at nice 10 with numba's default threads, episodes run to the end."""

    def __init__(self, platform: str, obj: str, n: int, **scene):
        import multiprocessing as mp

        self.workers = n
        self.pool = mp.get_context("spawn").Pool(n, initializer=_init_before, initargs=(platform, obj, scene))

    def map(self, genomes: np.ndarray) -> list:
        """As it was: ``workers * 4`` chunks dealt to whichever worker is free, no fresh world between them."""
        parts = [c for c in np.array_split(genomes, max(1, self.workers * 4)) if len(c)]
        return [e for part in self.pool.map(_evaluate_before, parts) for e in part]


def _evaluate_before(genomes: np.ndarray) -> list:
    return [workers._worker.evaluate(g).compact() for g in genomes]


def _init_before(platform: str, obj: str, scene: dict) -> None:
    import contextlib

    with contextlib.suppress(OSError):
        os.nice(workers.WORKER_NICENESS)
    workers._worker = _evaluator(platform, obj, True, **scene)


def cells_per_minute(platform: str, obj: str, budget: int, repeats: int) -> dict:
    make = search.make_pool
    out = {"before": [], "after": []}
    try:
        for _ in range(repeats):
            for k in out:
                search.make_pool = make if k == "after" else lambda p, o, w, c, **s: _BeforePool(p, o, w, **s)
                r = train(TrainConfig(platform, obj, budget, "me-scs", population=100, seed=0, workers=2))
                wall = r.history[-1][3]
                out[k].append(
                    {"cells": r.archive.n_success, "wall_s": wall, "cells_per_min": 60 * r.archive.n_success / wall}
                )
    finally:
        search.make_pool = make
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", help="default: the first discovered platform")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--agree", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--chunk", type=int, default=50)
    ap.add_argument("--cells-budget", type=int, default=400)
    ap.add_argument("--cells-repeats", type=int, default=2, help="before/after pairs of the 2-core runs")
    ap.add_argument("--skip", default="", help="comma-separated parts to leave out: agree, core, cells")
    ap.add_argument("--out", help="results file (default: a file of this run's own under runs/bench/)")
    args = ap.parse_args()
    args.platform = args.platform or first_platform()
    skip = set(filter(None, args.skip.split(",")))
    result = {
        "date": str(date.today()),
        "cpu": _cpu_model(),
        "cpus": CORES,
        "platform": args.platform,
        "object": args.object,
        "load_before": os.getloadavg(),
    }
    os.nice(workers.WORKER_NICENESS)  # this process measures at the workers' priority
    out = Path(args.out or f"runs/bench/qd_cost-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}-{os.getpid()}.json")
    out.parent.mkdir(parents=True, exist_ok=True)

    def save(key: str, value) -> None:  # after each part: a stopped run keeps what it measured
        result[key] = value
        result["load_after"] = os.getloadavg()
        out.write_text(json.dumps(result, indent=2))
        print(json.dumps(value, indent=1), flush=True)

    if "agree" not in skip:
        save("agreement", agreement(args.platform, args.object, args.agree))
    if "core" not in skip:
        save("per_core", per_core(args.platform, args.object, args.rounds, args.chunk))
    if "cells" not in skip:
        save("two_cores", cells_per_minute(args.platform, args.object, args.cells_budget, args.cells_repeats))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

"""Parallel evaluation: persistent pybullet workers in a local process pool, or Ray actors on a cluster.

Both map a list of genomes to evaluations in order, in chunks of ``CHUNK`` genomes whatever the number of workers,
each chunk evaluated from a fresh world (``GraspEpisode.fresh``). An outcome can depend on the episodes before it in
the same world (restoreState leaves contact history in place), so that is what makes a genome's result depend on its
chunk alone: for a fixed seed the archive is the same for any number of workers, either backend, in any order.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
from collections.abc import Sequence

import numpy as np

from qdgrasp.errors import QDGraspError
from qdgrasp.skills.grasp.train.evaluate import Evaluation, Evaluator

_worker: Evaluator | None = None
WORKER_NICENESS = 10  # evaluation is batch compute: it must never starve a robot driver's loop on the same machine
CHUNK = 10  # genomes per task; each task starts from a fresh world (~20 ms, against ~50 ms per evaluation)


def worker_setup() -> None:
    """How an evaluation process runs: at low priority, and with one numba thread.

    One thread because every IK call in an evaluation is a batch of one, and numba's parallel kernel pays a fork/join
    barrier per call: with 2 threads per worker and a worker per core, a call waited ~12 ms for a sibling thread
    under load against ~1 ms alone. The workers are the parallelism; the verdicts do not depend on the thread count.
    """
    import numba

    numba.set_num_threads(1)
    with contextlib.suppress(OSError):  # not permitted on some systems: priority is a courtesy, not a requirement
        os.nice(WORKER_NICENESS)


def _init(platform: str, obj: str, scene: dict) -> None:
    global _worker
    worker_setup()
    _worker = Evaluator(platform, obj, **scene)


def chunks(genomes: np.ndarray) -> list[np.ndarray]:
    """The tasks: ``CHUNK`` genomes each, in order, the same however many workers there are."""
    return [genomes[i : i + CHUNK] for i in range(0, len(genomes), CHUNK)]


def evaluate_chunk(evaluator: Evaluator, genomes: np.ndarray) -> list[Evaluation]:
    """One task: from a fresh world, the genomes one after the other."""
    evaluator.episode.fresh()
    return [evaluator.evaluate(g).compact() for g in genomes]


def _evaluate_chunk(genomes: np.ndarray) -> list[Evaluation]:
    return evaluate_chunk(_worker, genomes)


class LocalPool:
    """``workers`` processes, each with its own world (0: evaluate in this process); ``scene``: the Evaluator's
    keyword arguments."""

    def __init__(self, platform: str, obj: str, workers: int, **scene):
        self.workers = workers
        if workers <= 0:
            _init(platform, obj, scene)
            self.pool = None
        else:
            self.pool = mp.get_context("spawn").Pool(workers, initializer=_init, initargs=(platform, obj, scene))

    def map(self, genomes: np.ndarray) -> list[Evaluation]:
        tasks = chunks(genomes)
        parts = map(_evaluate_chunk, tasks) if self.pool is None else self.pool.map(_evaluate_chunk, tasks, 1)
        return [e for part in parts for e in part]

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool.join()


class RayPool:
    """The same evaluations on Ray actors (``address``: 'auto', 'ray://host:port', or None for a local instance)."""

    def __init__(self, platform: str, obj: str, workers: int, address: str | None, **scene):
        try:
            import ray
        except ImportError as exc:
            raise QDGraspError("--cluster needs Ray: pip install 'qdgrasp[ray]'") from exc
        self.ray = ray
        if not ray.is_initialized():
            ray.init(
                address=address,
                include_dashboard=False,
                log_to_driver=False,
                **({} if address else {"num_cpus": max(1, workers)}),
            )
        actor = ray.remote(_RayWorker)
        self.actors = [actor.remote(platform, obj, **scene) for _ in range(max(1, workers))]

    def map(self, genomes: np.ndarray) -> list[Evaluation]:
        futures = [self.actors[i % len(self.actors)].evaluate.remote(c) for i, c in enumerate(chunks(genomes))]
        return [e for part in self.ray.get(futures) for e in part]

    def close(self) -> None:
        for a in self.actors:
            self.ray.kill(a)


class _RayWorker:
    def __init__(self, platform: str, obj: str, **scene):
        worker_setup()
        self.evaluator = Evaluator(platform, obj, **scene)

    def evaluate(self, genomes: Sequence[np.ndarray]) -> list[Evaluation]:
        return evaluate_chunk(self.evaluator, genomes)


def make_pool(platform: str, obj: str, workers: int, cluster: str | None, **scene):
    if cluster is None:
        return LocalPool(platform, obj, workers, **scene)
    return RayPool(platform, obj, workers, None if cluster == "local" else cluster, **scene)

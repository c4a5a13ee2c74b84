"""The QD search loop: ME-scs (success-greedy MAP-Elites), ME-rand and random sampling under the same budget.

Population N per generation, Gaussian mutation (sigma 0.5) on 30% of the genes, clipped to [-1, 1], no crossover;
re-initialisation after ``reinit_after`` generations without any success (Huber et al. 2023). ``seed_from``: the
first generations are another repertoire's genomes instead (``seed_genomes``), for faces where random genomes
almost never grasp. Checkpoints every
``checkpoint_every`` evaluations; ``resume=True`` continues from the checkpoint exactly where it stopped.
"""

from __future__ import annotations

import os
import pickle
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from qdgrasp.errors import ConfigError
from qdgrasp.skills.grasp.train.archive import Elite, GridArchive
from qdgrasp.skills.grasp.train.evaluate import Evaluator
from qdgrasp.skills.grasp.train.genome import ENCODINGS, TOP_DOWN
from qdgrasp.skills.grasp.train.workers import make_pool

ALGORITHMS = ("me-scs", "me-rand", "random")


@dataclass
class TrainConfig:
    platform: str
    object: str
    budget: int = 20000
    algorithm: str = "me-scs"
    population: int = 100
    seed: int = 0
    cell_size: float = 0.01
    mutation_sigma: float = 0.5
    mutation_rate: float = 0.3
    reinit_after: int = 500
    workers: int = 2
    cluster: str | None = None
    checkpoint: str | None = None
    checkpoint_every: int = 1000
    target_cells: int | None = None  # stop early once this many successful cells are filled
    stance: str = "mesh"  # how the object rests at O_sim: "mesh" (its own up axis) or "edge" (flat objects on edge)
    init: str = "random"  # first population: "random" (as published) or "topdown" (orientation genes at top-down)
    encoding: str = "compact"  # the genome: "compact" (non-redundant, object-relative) or "published" (18 genes)
    object_xy: tuple[float, float] | None = None  # where the object rests (m); None: the platform's training.object_xy
    object_yaw: float | None = None  # its yaw (rad); None: the platform's training.object_yaw
    face: int | None = None  # the stable face it rests on (objects.faces), instead of ``stance``
    seed_from: str | None = None  # a repertoire file whose genomes are the first population (``seed_genomes``)

    @property
    def scene(self) -> dict:
        """The Evaluator's scene arguments."""
        return {
            "stance": self.stance,
            "encoding": self.encoding,
            "o_sim_xy": self.object_xy,
            "o_sim_yaw": self.object_yaw,
            "face": self.face,
        }

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise ConfigError(f"unknown algorithm '{self.algorithm}'; choose one of {', '.join(ALGORITHMS)}")
        if self.encoding not in ENCODINGS:
            raise ConfigError(f"unknown encoding '{self.encoding}'; choose one of {', '.join(ENCODINGS)}")
        if self.init not in ("random", "topdown"):
            raise ConfigError(f"init must be 'random' or 'topdown'; found '{self.init}'")
        if self.budget < 1 or self.population < 1:
            raise ConfigError("budget and population must be positive")


@dataclass
class TrainResult:
    config: TrainConfig
    archive: GridArchive
    T_W_Osim: np.ndarray
    evaluations: int
    history: list[tuple[int, int, float, float]] = field(default_factory=list)  # evals, success cells, cov., s


def mutate(parents: np.ndarray, rng: np.random.Generator, sigma: float, rate: float) -> np.ndarray:
    mask = rng.random(parents.shape) < rate
    return np.clip(parents + mask * rng.normal(0.0, sigma, parents.shape), -1.0, 1.0)


def train(cfg: TrainConfig, resume: bool = False, progress: Callable[[str], None] | None = None) -> TrainResult:
    scene = cfg.scene
    local = Evaluator(cfg.platform, cfg.object, **scene)
    space, T_W_Osim = local.space, local.T_W_Osim
    local.close()
    archive = GridArchive.around(space.descriptor_box, cfg.cell_size)
    rng = np.random.default_rng(cfg.seed)
    evals, dry, history, elapsed0 = 0, 0, [], 0.0
    if resume and cfg.checkpoint and Path(cfg.checkpoint).exists():
        with open(cfg.checkpoint, "rb") as f:
            ck = pickle.load(f)
        mine = {k: v for k, v in asdict(cfg).items() if k not in RESUMABLE}
        theirs = {k: v for k, v in ck["config"].items() if k not in RESUMABLE}
        if mine != theirs:
            differ = sorted(k for k in mine if mine[k] != theirs.get(k))
            raise ConfigError(f"checkpoint {cfg.checkpoint} was written by another configuration ({differ} differ)")
        archive.load_state(ck["archive"])
        rng.bit_generator.state = ck["rng"]
        evals, dry, history, elapsed0 = ck["evals"], ck["dry"], ck["history"], ck["elapsed"]
    seeds = seed_genomes(cfg.seed_from, cfg, space.dim) if cfg.seed_from else np.zeros((0, space.dim))
    pool = make_pool(cfg.platform, cfg.object, cfg.workers, cfg.cluster, **scene)
    t0 = time.monotonic() - elapsed0
    last_ck = evals
    try:
        while evals < cfg.budget and not (cfg.target_cells and archive.n_success >= cfg.target_cells):
            n = min(cfg.population, cfg.budget - evals)
            if evals < len(seeds):  # the seeds first, in order (a resumed run knows where it was from evals)
                genomes = seeds[evals : evals + n]
                n = len(genomes)
            elif cfg.algorithm == "random" or not archive.cells or dry >= cfg.reinit_after:
                genomes = space.random(rng, n)
                if cfg.init == "topdown" and cfg.algorithm != "random":
                    genomes = space.with_orientation(genomes, _world_top_down(T_W_Osim, rng, n))
                dry = 0 if dry >= cfg.reinit_after else dry
            else:
                parents = archive.select(n, rng, success_greedy=cfg.algorithm == "me-scs")
                genomes = mutate(np.array([p.genome for p in parents]), rng, cfg.mutation_sigma, cfg.mutation_rate)
            results = pool.map(genomes)
            for g, r in zip(genomes, results, strict=True):
                if r.descriptor is None:
                    continue
                archive.insert(Elite(g, r.success, r.quality, r.descriptor, r if r.success else None), rng)
            dry = 0 if archive.n_success else dry + 1
            evals += n
            history.append((evals, archive.n_success, archive.coverage, time.monotonic() - t0))
            if progress:
                dt = time.monotonic() - t0
                progress(
                    f"{cfg.algorithm} {cfg.platform}/{cfg.object}: {evals}/{cfg.budget} evals "
                    f"({evals / max(dt, 1e-9):.0f}/s), {archive.n_success} successful cells, "
                    f"coverage {100 * archive.coverage:.1f}%"
                )
            if cfg.checkpoint and evals - last_ck >= cfg.checkpoint_every:
                _checkpoint(cfg, archive, rng, evals, dry, history, time.monotonic() - t0)
                last_ck = evals
    finally:
        pool.close()
    if cfg.checkpoint:
        _checkpoint(cfg, archive, rng, evals, dry, history, time.monotonic() - t0)
    return TrainResult(cfg, archive, T_W_Osim, evals, history)


def seed_genomes(path: str, cfg: TrainConfig, dim: int) -> np.ndarray:
    """The genomes of the repertoire at ``path`` (same platform, object and encoding), to start a search from.

    Genomes are object-relative, so the same genome on another face is the same grasp of the object, the world
    trajectory turned with the object (``T_W_O' . T_O_TCP``, the re-expression of Adapt's eq. 3 between faces): those
    that do not run into the table or out of reach there grasp the lying object from the first generation on.
    """
    from qdgrasp.skills.grasp.repertoire import Repertoire

    rep = Repertoire.load(path)
    if (rep.platform, rep.object) != (cfg.platform, cfg.object):
        raise ConfigError(
            f"{path}: seeds must come from a {cfg.platform}/{cfg.object} repertoire, not {rep.platform}/{rep.object}"
        )
    if rep.meta.get("encoding", "compact") != cfg.encoding:
        raise ConfigError(
            f"{path}: its genomes are in the {rep.meta.get('encoding', 'compact')} encoding, not {cfg.encoding}"
        )
    genomes = np.array([t.genome for t in rep.trajectories if t.genome is not None and len(t.genome) == dim])
    if not len(genomes):
        raise ConfigError(f"{path}: no {dim}-gene genome to seed from")
    return np.clip(genomes, -1.0, 1.0)


def _world_top_down(T_W_Osim: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """Object-frame orientations (n,3,3) of TCPs pointing straight down in the world (random yaw), whatever way
    the object rests: R_O_TCP = R_W_O^T . Rz(yaw) . TOP_DOWN."""
    from scipy.spatial.transform import Rotation

    yaw = rng.uniform(-np.pi / 2, np.pi / 2, n)
    return T_W_Osim[:3, :3].T @ Rotation.from_euler("z", yaw[:, None]).as_matrix() @ TOP_DOWN  # (n, 1): one axis


# what may differ between a run and its resumption
RESUMABLE = ("budget", "workers", "cluster", "target_cells", "checkpoint_every")


def _checkpoint(cfg, archive, rng, evals, dry, history, elapsed) -> None:
    path = Path(cfg.checkpoint)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        pickle.dump(
            {
                "config": asdict(cfg),
                "archive": archive.state(),
                "rng": rng.bit_generator.state,
                "evals": evals,
                "dry": dry,
                "history": history,
                "elapsed": elapsed,
            },
            f,
        )
    tmp.replace(path)


def print_progress(line: str) -> None:
    sys.stderr.write("\r" + line.ljust(100))
    sys.stderr.flush()

"""A MAP-Elites grid archive with the ME-scs insertion and selection rules (Huber et al. 2023).

Insertion into a descriptor cell: empty -> insert; child successful and elite not -> replace; child failed and elite
successful -> keep; both failed -> replace with probability 0.5; both successful -> keep the fitter.
Selection (ME-scs): N parents uniformly among the successful elites; with fewer than N successes, all of them plus
elites drawn uniformly from the whole archive. ME-rand draws the N parents uniformly from the whole archive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Elite:
    genome: np.ndarray
    success: bool
    quality: float
    descriptor: np.ndarray
    payload: object = None  # the evaluation (pose sequence, synergy...) for successful elites


class GridArchive:
    def __init__(self, lower, upper, shape):
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.shape = tuple(int(s) for s in shape)
        self.cells: dict[tuple[int, ...], Elite] = {}

    @classmethod
    def around(cls, box: np.ndarray, cell_size: float) -> GridArchive:
        shape = np.maximum(1, np.ceil((box[1] - box[0]) / cell_size)).astype(int)
        return cls(box[0], box[1], shape)

    def index(self, descriptor: np.ndarray) -> tuple[int, ...]:
        frac = (np.asarray(descriptor, float) - self.lower) / (self.upper - self.lower)
        idx = np.clip(np.floor(frac * self.shape).astype(int), 0, np.array(self.shape) - 1)
        return tuple(int(i) for i in idx)

    def insert(self, child: Elite, rng: np.random.Generator) -> bool:
        """ME-scs insertion; returns True when the child entered the archive."""
        cell = self.index(child.descriptor)
        elite = self.cells.get(cell)
        if elite is None:
            take = True
        elif child.success != elite.success:
            take = child.success
        elif not child.success:
            take = bool(rng.random() < 0.5)
        else:
            take = child.quality > elite.quality
        if take:
            self.cells[cell] = child
        return take

    def successes(self) -> list[Elite]:
        return [e for e in self.cells.values() if e.success]

    @property
    def n_success(self) -> int:
        return sum(e.success for e in self.cells.values())

    @property
    def coverage(self) -> float:
        return len(self.cells) / float(np.prod(self.shape))

    def select(self, n: int, rng: np.random.Generator, success_greedy: bool = True) -> list[Elite]:
        everyone = list(self.cells.values())
        if not everyone:
            return []
        if not success_greedy:
            return [everyone[i] for i in rng.integers(0, len(everyone), n)]
        good = self.successes()
        if len(good) >= n:
            return [good[i] for i in rng.integers(0, len(good), n)]
        return good + [everyone[i] for i in rng.integers(0, len(everyone), n - len(good))]

    def state(self) -> list[tuple]:
        """Picklable contents, sorted by cell (checkpoints; comparing archives)."""
        return [(c, e.genome, e.success, e.quality, e.descriptor, e.payload) for c, e in sorted(self.cells.items())]

    def load_state(self, state: list[tuple]) -> None:
        self.cells = {tuple(c): Elite(g, s, q, d, p) for c, g, s, q, d, p in state}

"""What flows between the grasp skill's behaviours on the blackboard: frozen records, each written by one behaviour.

Detect -> EstimatePose writes ``Located`` (the pose hypotheses and the table they stand on) -> Track writes the pose
and its alternatives (arrays) -> Adapt writes ``AdaptedSet`` -> Filter writes ``Candidates`` -> Plan writes a
``GraspPlan`` and, on its own port, the ``Tried`` record of the candidates it planned. Nothing downstream changes what
it read: a value is replaced by writing a new one, so every blackboard entry is what its writer wrote.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # kept light: loading a tree imports this module's names only when it checks a value
    from qdgrasp.perception.pose import PoseEstimate
    from qdgrasp.perception.segment import TablePlane
    from qdgrasp.skills.grasp.feasibility import Verdict


def frozen(a) -> np.ndarray:
    """A read-only float view of ``a`` (no copy when it is float already): a record on the blackboard cannot be
    changed through an array it holds."""
    out = np.asarray(a, dtype=float).view()
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Located:
    """EstimatePose's result: perception's ranked pose hypotheses of the object, and the table the detection found
    (what tracking tells a resting object from the table by)."""

    estimate: PoseEstimate
    table: TablePlane | None

    @property
    def object(self) -> str:
        return self.estimate.object


@dataclass(frozen=True, eq=False)
class AdaptedSet:
    """Repertoire trajectories rigidly moved to each object pose hypothesis (eq. 3).

    ``poses`` (H,4,4): the hypotheses, best first, each already the symmetric equivalent nearest the training pose
    (the pose every later step uses); ``tcp[h][j]``: the (M,4,4) waypoints of trajectory ``indices[j]`` under
    hypothesis ``h``.
    """

    object: str
    poses: np.ndarray
    indices: tuple[int, ...]
    tcp: tuple[tuple[np.ndarray, ...], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "poses", frozen(self.poses))
        object.__setattr__(self, "indices", tuple(int(i) for i in self.indices))
        object.__setattr__(self, "tcp", tuple(tuple(frozen(t) for t in per_pose) for per_pose in self.tcp))
        if self.poses.ndim != 3 or len(self.tcp) != len(self.poses):
            raise ValueError(f"AdaptedSet: {len(self.tcp)} trajectory sets for poses of shape {self.poses.shape}")
        if any(len(per_pose) != len(self.indices) for per_pose in self.tcp):
            raise ValueError(f"AdaptedSet: every pose needs one adapted trajectory per index ({len(self.indices)})")

    @property
    def best(self) -> np.ndarray:
        """The best hypothesis' object pose."""
        return self.poses[0]

    def __len__(self) -> int:
        return len(self.poses)

    def hypothesis(self, h: int) -> AdaptedSet:
        """The set restricted to hypothesis ``h``."""
        return AdaptedSet(self.object, self.poses[h : h + 1], self.indices, self.tcp[h : h + 1])


@dataclass(frozen=True)
class Candidate:
    """A feasible repertoire trajectory: its index, and the filter's verdict (joint path) under the best pose."""

    index: int
    verdict: Verdict


@dataclass(frozen=True, eq=False)
class Candidates:
    """Filter's ranking: the trajectories to try, in order, for the object at ``pose`` (the best hypothesis, as
    adapted: the scene they were checked in, and the one their approach is planned in)."""

    object: str
    pose: np.ndarray
    items: tuple[Candidate, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", frozen(self.pose))
        object.__setattr__(self, "items", tuple(self.items))

    def __len__(self) -> int:
        return len(self.items)

    @property
    def indices(self) -> tuple[int, ...]:
        return tuple(c.index for c in self.items)

    def next(self, tried: Tried | None) -> Candidate | None:
        """The first candidate not yet tried (``tried``: Plan's record, which counts only for this very set)."""
        done = set(tried.of(self)) if tried is not None else set()
        return next((c for c in self.items if c.index not in done), None)


@dataclass(frozen=True, eq=False)
class Tried:
    """Plan's record of the candidates it planned, in order, for one ``Candidates`` set (a new set from a new look
    starts with none tried; Filter puts the ones tried in the previous set last)."""

    candidates: Candidates
    indices: tuple[int, ...] = ()

    def of(self, candidates: Candidates) -> tuple[int, ...]:
        """The indices tried among ``candidates``: none when this record is about another set."""
        return self.indices if candidates is self.candidates else ()

    def plus(self, index: int) -> Tried:
        return Tried(self.candidates, (*self.indices, int(index)))

"""Adapt, then filter: which repertoire trajectories are feasible with the object at a pose.

One implementation for every caller: the Filter behaviour (under each pose hypothesis), the mission's search for a
reachable random pose, and the paper's adaptation experiment (a grid of poses). The filter itself is
``feasibility.FeasibilityFilter``; this module only feeds it adapted trajectories and ranks what it keeps.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qdgrasp.objects import load_object
from qdgrasp.skills.grasp.adapt import adapt, check_object_pose, nearest_symmetric
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter, FilterConfig, Verdict
from qdgrasp.skills.grasp.flow import AdaptedSet, Candidate, Candidates, Tried
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.scene import OBJECT, collision_scene
from qdgrasp.skills.grasp.select import DEFAULT_STRATEGY, SelectionError, check_strategy, rank


def adapt_set(rep: Repertoire, poses: np.ndarray, indices: Sequence[int] | None = None) -> AdaptedSet:
    """Trajectories ``indices`` (default: all) of ``rep`` adapted (eq. 3) to object poses ``poses`` (4,4) or (P,4,4),
    used as given (see ``adapt_to_hypotheses`` for perceived poses)."""
    poses = np.asarray(poses, dtype=float)
    poses = poses[None] if poses.ndim == 2 else poses
    idx = tuple(range(len(rep))) if indices is None else tuple(int(i) for i in indices)
    if len(poses) == 1:  # one pose: one small product per trajectory
        tcp = [[adapt(rep.trajectories[k].tcp_poses, rep.T_W_Osim, poses[0]) for k in idx]]
    else:  # many poses: one batched product per trajectory, (P, M, 4, 4)
        per_k = [adapt(rep.trajectories[k].tcp_poses, rep.T_W_Osim, poses) for k in idx]
        tcp = [[a[p] for a in per_k] for p in range(len(poses))]
    return AdaptedSet(rep.object, poses, idx, tuple(tuple(t) for t in tcp))


def adapt_to_hypotheses(rep: Repertoire, poses: np.ndarray, table_height: float = 0.0) -> AdaptedSet:
    """Perceived object poses (best first) checked (AdaptError: under the table, not rigid), each replaced by its
    symmetric equivalent nearest the training pose, and every trajectory adapted to each."""
    obj = load_object(rep.object)
    poses = check_object_pose(poses, table_height, com_O=obj.com)
    poses = nearest_symmetric(poses, obj.symmetry.transforms(), rep.T_W_Osim)
    return adapt_set(rep, poses)


def feasible_at(
    filt: FeasibilityFilter,
    rep: Repertoire,
    at: np.ndarray | AdaptedSet,
    indices: Sequence[int] | None = None,
    q_seed: np.ndarray | None = None,
) -> list[list[Verdict]]:
    """``verdicts[p][j]``: trajectory ``indices[j]`` (default: every adapted one) with the object at pose ``p``.

    ``at``: object poses (4,4) or (P,4,4), adapted here, or an ``AdaptedSet`` adapted already. Every (trajectory,
    pose) pair goes to the filter in one batch; when the filter's scene holds the object (``filt.object_body``) it
    is moved to each pose for the collision checks of that pose's pairs.
    """
    adapted = at if isinstance(at, AdaptedSet) else adapt_set(rep, at, indices)
    col = {k: j for j, k in enumerate(adapted.indices)}
    ks = adapted.indices if indices is None else tuple(int(k) for k in indices)
    missing = [k for k in ks if k not in col]
    if missing:
        raise ValueError(f"feasible_at: trajectories {missing} were not adapted")
    closing = [rep.trajectories[k].closing_index for k in ks]
    synergies = [rep.trajectories[k].synergy for k in ks]
    P = len(adapted)
    if filt.object_body is not None:  # pose-major, the object moved to each pose for its trajectories' checks
        flat = filt.filter_batch(
            [adapted.tcp[p][col[k]] for p in range(P) for k in ks],
            closing * P,
            synergies * P,
            q_seed=q_seed,
            object_poses=np.repeat(adapted.poses, len(ks), axis=0),
        )
        return [flat[p * len(ks) : (p + 1) * len(ks)] for p in range(P)]
    flat = filt.filter_batch(
        [adapted.tcp[p][col[k]] for k in ks for p in range(P)],
        [c for c in closing for _ in range(P)],
        [s for s in synergies for _ in range(P)],
        q_seed=q_seed,
    )
    return [[flat[j * P + p] for j in range(len(ks))] for p in range(P)]


class NoFeasibleTrajectory(SelectionError):
    """No trajectory is feasible under any hypothesis; ``verdicts`` says why, per trajectory (best hypothesis)."""

    def __init__(self, message: str, verdicts: list[Verdict]):
        super().__init__(message)
        self.verdicts = verdicts


def find_candidates(
    platform,
    rep: Repertoire,
    adapted: AdaptedSet,
    q_now: np.ndarray,
    table_height: float = 0.0,
    strategy: str = DEFAULT_STRATEGY,
    keep: int = 10,
    previous: Tried | None = None,
    progress=lambda _msg: None,
) -> Candidates:
    """Filter's work: every trajectory under the best hypothesis (the fast pass; the IK branch search for those it
    rejects when fewer than ``keep`` remain), the alternatives re-checking only those feasible under it; ranked by
    support over the hypotheses, then ``strategy``; the trajectories ``previous`` records as tried go last.
    SelectionError for an unknown strategy; NoFeasibleTrajectory when none is feasible."""
    check_strategy(strategy)  # before the work, not mistaken for "nothing feasible" after it
    checker = collision_scene(platform, table_height, rep.object, adapted.best)
    fast = FeasibilityFilter(platform, checker, object_body=OBJECT, cfg=FilterConfig(search=False))
    best = adapted.hypothesis(0)
    verdicts = feasible_at(fast, rep, best, q_seed=q_now)[0]
    rejected = [adapted.indices[j] for j, v in enumerate(verdicts) if not v.feasible]
    if len(verdicts) - len(rejected) < keep:  # too few to rank and retry: search the IK branches
        search = FeasibilityFilter(platform, checker, object_body=OBJECT)
        found = feasible_at(search, rep, best, rejected, q_seed=q_now)[0]
        at = {k: j for j, k in enumerate(adapted.indices)}
        for k, v in zip(rejected, found, strict=True):
            verdicts[at[k]] = v
    feasible = np.zeros((len(adapted), len(rep)), bool)
    feasible[0, list(adapted.indices)] = [v.feasible for v in verdicts]
    progress(f"{int(feasible[0].sum())} of {len(rep)} trajectories feasible")
    _support(fast, rep, adapted, feasible, strategy, keep, q_now)
    by_index = dict(zip(adapted.indices, verdicts, strict=True))
    try:
        order = rank(rep, feasible, strategy, k=keep)
    except SelectionError:
        raise NoFeasibleTrajectory(
            f"no feasible trajectory for {rep.object} ({count_reasons(verdicts)})", verdicts
        ) from None
    tried = set(previous.indices) if previous is not None else set()
    order = [i for i in order if i not in tried] + [i for i in order if i in tried]
    return Candidates(rep.object, adapted.best, tuple(Candidate(i, by_index[i]) for i in order))


def _support(fast, rep, adapted, feasible, strategy, keep, q_now) -> None:
    """Fill ``feasible[h]`` (h >= 1, the alternative hypotheses) for the trajectories feasible under the best one, as
    far as the ranking's first ``keep`` need it. With "quality" and "robust" the ranking is support first, then a
    fixed per-trajectory order (``rank`` of the best hypothesis alone), so the trajectories are checked in that
    order, ``keep`` missing at a time, and the check stops once ``keep`` are feasible under every hypothesis: none
    after them can rank before them. The rest keep the support of the best hypothesis alone; the first ``keep`` are
    the ones checking all would give (tests/test_filter_mission.py). "diverse" orders the whole set: all checked."""
    alive = [int(k) for k in np.flatnonzero(feasible[0])]
    if len(adapted) == 1 or not alive:
        return
    lazy = strategy in ("quality", "robust")
    todo = rank(rep, feasible[0], strategy) if lazy else alive
    full, pos = 0, 0
    while pos < len(todo) and not (lazy and full >= keep):
        chunk = todo[pos : pos + (max(1, keep - full) if lazy else len(todo))]
        pos += len(chunk)
        others = AdaptedSet(adapted.object, adapted.poses[1:], adapted.indices, adapted.tcp[1:])
        for h, vs in enumerate(feasible_at(fast, rep, others, chunk, q_seed=q_now), start=1):
            feasible[h, chunk] = [v.feasible for v in vs]
        full += int(feasible[:, chunk].all(axis=0).sum())


def count_reasons(verdicts: list[Verdict]) -> str:
    """'12 feasible, 3 ik, ...': the verdicts counted by the check that decided them, most frequent first."""
    counts: dict[str, int] = {}
    for v in verdicts:
        counts[v.check or "feasible"] = counts.get(v.check or "feasible", 0) + 1
    return ", ".join(f"{n} {k}" for k, n in sorted(counts.items(), key=lambda kv: -kv[1]))

"""Choosing among the feasible trajectories: best quality, most robust, most diverse, by region of the object, and
ambiguity-aware (prefer trajectories that stay feasible under every plausible object pose perception returned)."""

from __future__ import annotations

import numpy as np

from qdgrasp.errors import QDGraspError
from qdgrasp.skills.grasp.repertoire import Repertoire

STRATEGIES = ("quality", "robust", "diverse", "region")
DEFAULT_STRATEGY = "robust"  # every shipped repertoire is scored; at 50 executions per object it beat quality
# where they differ (ur5_sih box 78 vs 24 %, can 74 vs 36 %, mug 96 vs 86 %; docs/benchmarks.md)
Z95 = 1.959963984540054


class SelectionError(QDGraspError):
    """Nothing to select (no feasible trajectory, an empty region) or an unknown strategy."""


def check_strategy(strategy: str) -> str:
    """``strategy`` when it is one of ``STRATEGIES``; else a SelectionError listing them."""
    if strategy not in STRATEGIES:
        raise SelectionError(f"unknown selection strategy '{strategy}'; choose one of {', '.join(STRATEGIES)}")
    return strategy


def rank(
    rep: Repertoire,
    feasible: np.ndarray,
    strategy: str = DEFAULT_STRATEGY,
    k: int | None = None,
    region: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[int]:
    """Indices of feasible trajectories in the order to try them.

    ``feasible`` (K,) bools or (H,K) for H pose hypotheses with hypothesis weights implied equal: then trajectories
    feasible under more hypotheses come first (ambiguity-aware), the strategy ordering the ties.
    ``region``: (lower, upper) corners of a box in the object frame; only first touches inside it qualify.
    ``robust``: by the 95 % lower bound of the robustness score (unmeasured last), then quality: a score from more
    trials outranks a lucky one from fewer (18 of 20 before 9 of 10); on a repertoire without scores, as ``quality``.
    """
    check_strategy(strategy)
    F = np.atleast_2d(np.asarray(feasible, bool))
    if F.shape[1] != len(rep):
        raise SelectionError(f"{F.shape[1]} verdicts for a repertoire of {len(rep)} trajectories")
    support = F.mean(axis=0)  # fraction of the pose hypotheses under which each trajectory is feasible
    quality = np.array([t.quality for t in rep.trajectories])
    score = np.array([t.robustness for t in rep.trajectories])
    lower = rep.robustness_interval()[0]  # most surely robust first; the score itself where no trial count is known
    robust = np.nan_to_num(np.where(np.isnan(lower), score, lower), nan=-1.0)
    desc = np.array([t.descriptor for t in rep.trajectories]).reshape(-1, 3)
    ok = support > 0
    if strategy == "region":
        if region is None:
            raise SelectionError("strategy 'region' needs region=(lower, upper) in the object frame")
        lo, hi = map(np.asarray, region)
        ok &= np.all((desc >= lo) & (desc <= hi), axis=1)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        raise SelectionError("no feasible trajectory" + (" in the requested region" if strategy == "region" else ""))
    if strategy == "diverse":
        order = _farthest_first(desc[idx], quality[idx])
        idx = idx[order]
        idx = idx[np.argsort(-support[idx], kind="stable")]
    else:
        key = robust[idx] if strategy == "robust" else quality[idx]
        idx = idx[np.lexsort((-quality[idx], -key, -support[idx]))]
    return [int(i) for i in (idx if k is None else idx[:k])]


def _farthest_first(points: np.ndarray, quality: np.ndarray) -> np.ndarray:
    """Greedy farthest-point order in descriptor space, starting from the best quality: spread grasps around."""
    order = [int(np.argmax(quality))]
    dist = np.linalg.norm(points - points[order[0]], axis=1)
    for _ in range(len(points) - 1):
        nxt = int(np.argmax(dist))
        order.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(points - points[nxt], axis=1))
    return np.array(order)


def wilson(rate, n, z: float = Z95) -> tuple[np.ndarray, np.ndarray]:
    """The Wilson score interval (95 % by default) of success rates measured over ``n`` trials (one count for all, or
    one per rate); NaN where a rate is NaN (not measured) or its count is 0."""
    p = np.asarray(rate, float)
    n = np.broadcast_to(np.asarray(n, float), p.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    bad = ~(n > 0)
    return np.where(bad, np.nan, centre - half), np.where(bad, np.nan, centre + half)

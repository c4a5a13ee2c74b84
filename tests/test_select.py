"""Selection strategies, including the ambiguity-aware choice across pose hypotheses."""

from __future__ import annotations

import numpy as np
import pytest

from qdgrasp.skills.grasp.repertoire import Repertoire, Trajectory
from qdgrasp.skills.grasp.select import SelectionError, rank


def _rep():
    d = [[0.0, 0, 0], [0.001, 0, 0], [0.1, 0, 0], [0.0, 0.1, 0], [-0.05, 0, 0.05]]
    q = [0.9, 0.8, 0.5, 0.6, 0.7]
    r = [0.2, float("nan"), 0.9, 0.5, 0.1]
    return Repertoire(
        "fr3",
        "mug",
        np.eye(4),
        [
            Trajectory(np.tile(np.eye(4), (3, 1, 1)), "close", 1, q[i], True, np.array(d[i]), r[i], np.zeros(12))
            for i in range(5)
        ],
    )


def test_quality_and_robust_orders():
    rep = _rep()
    feas = np.ones(5, bool)
    assert rank(rep, feas, "quality") == [0, 1, 4, 3, 2]
    assert rank(rep, feas, "robust")[:2] == [2, 3]
    feas[0] = False
    assert rank(rep, feas, "quality", k=2) == [1, 4]


def test_diverse_spreads_first_touches():
    rep = _rep()
    order = rank(rep, np.ones(5, bool), "diverse")
    assert order[0] == 0 and order.index(1) == 4  # the near-duplicate of the first comes last


def test_region_keeps_only_touches_inside():
    rep = _rep()
    assert rank(rep, np.ones(5, bool), "region", region=([0.05, -1, -1], [1, 1, 1])) == [2]
    with pytest.raises(SelectionError, match="region"):
        rank(rep, np.ones(5, bool), "region", region=([5, 5, 5], [6, 6, 6]))
    with pytest.raises(SelectionError, match="needs region"):
        rank(rep, np.ones(5, bool), "region")


def test_ambiguity_aware_prefers_trajectories_feasible_under_every_hypothesis():
    rep = _rep()
    F = np.array([[1, 1, 1, 0, 1], [0, 1, 1, 0, 1], [0, 0, 1, 1, 1]], bool)  # 3 pose hypotheses
    assert rank(rep, F, "quality")[:2] == [4, 2]  # feasible under all three, best quality first
    assert rank(rep, F, "quality")[2] == 1


def test_errors():
    rep = _rep()
    with pytest.raises(SelectionError, match="no feasible"):
        rank(rep, np.zeros(5, bool))
    with pytest.raises(SelectionError, match="unknown selection strategy"):
        rank(rep, np.ones(5, bool), "vibes")
    with pytest.raises(SelectionError, match="4 verdicts"):
        rank(rep, np.ones(4, bool))

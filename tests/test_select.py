"""Selection strategies, including the ambiguity-aware choice across pose hypotheses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from qdgrasp.skills.grasp.repertoire import Repertoire, Trajectory
from qdgrasp.skills.grasp.select import SelectionError, rank, wilson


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


def test_robust_ranks_by_score_and_unscored_trajectories_go_last():
    rep = _rep()
    assert rank(rep, np.ones(5, bool), "robust") == [2, 3, 0, 4, 1]
    assert rank(rep, np.ones(5, bool)) == rank(rep, np.ones(5, bool), "robust")  # robust is the default
    unscored = Repertoire(
        rep.platform, rep.object, rep.T_W_Osim, [replace(t, robustness=float("nan")) for t in rep.trajectories]
    )
    assert rank(unscored, np.ones(5, bool), "robust") == rank(unscored, np.ones(5, bool), "quality")  # no scores


def test_robust_ranks_a_score_from_more_trials_before_an_equal_one_from_fewer():
    rep = _rep()
    same = [replace(t, robustness=0.9) for t in rep.trajectories[:3]]  # qualities 0.9, 0.8, 0.5
    trials = {"robustness_trials": 10, "robustness_trials_each": [10, 10, 20]}  # the last one confirmed
    confirmed = Repertoire(rep.platform, rep.object, rep.T_W_Osim, same, trials)
    assert rank(confirmed, np.ones(3, bool), "robust") == [2, 0, 1]  # 18 of 20 before 9 of 10, then quality
    perfect = Repertoire(rep.platform, rep.object, rep.T_W_Osim, [replace(same[0], robustness=1.0), *same[1:]], trials)
    assert rank(perfect, np.ones(3, bool), "robust")[0] == 0  # 10 of 10 (at least 0.72) before 18 of 20 (0.70)


def test_wilson_interval():
    lo, hi = wilson([0.0, 0.5, 1.0, float("nan")], 10)
    np.testing.assert_allclose(lo[:3], [0.0, 0.2366, 0.7225], atol=1e-4)
    np.testing.assert_allclose(hi[:3], [0.2775, 0.7634, 1.0], atol=1e-4)
    assert np.isnan(lo[3]) and np.all(np.isnan(wilson([0.5], 0)[0]))
    lo20, hi20 = wilson([0.5], 40)
    assert lo20[0] > lo[1] and hi20[0] < hi[1]  # more trials, a tighter interval
    each, _ = wilson([0.5, 0.5, 0.5], [10, 40, 0])  # one count per rate
    np.testing.assert_allclose(each[:2], [lo[1], lo20[0]])
    assert np.isnan(each[2])

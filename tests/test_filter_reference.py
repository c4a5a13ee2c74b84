"""The filter against an independent reference (tests/filter_oracle.py: placo IK, its own seeds and graph search),
on a small fixed sample of the paper's translation grid and of the rotated grid; every path, the filter's and the
reference's, replayed through the project's checks. The full grids run in bench/filter.py."""

from __future__ import annotations

import numpy as np
import pytest

from qdgrasp.skills.grasp.experiment import grid_filter, grid_pairs
from qdgrasp.skills.grasp.feasibility import FilterConfig
from qdgrasp.skills.grasp.repertoire import Repertoire

from filter_oracle import Judge, compare, stratified

PAIRS = 14  # per grid: half drawn among what one IK branch rejects (the hard cases), half at random


def _setup(platform):
    path = platform.folder / "repertoires" / "mug.npz"
    if not path.exists():
        pytest.skip(f"{platform.name} ships no mug repertoire")
    rep = Repertoire.load(path, platform=platform.name)
    picks = np.random.default_rng(0).choice(len(rep), size=min(5, len(rep)), replace=False)
    return rep, picks, grid_filter(platform)


@pytest.mark.parametrize("kind", ["translation", "random_rotation"])
def test_no_false_accepts_and_no_false_rejects_on_a_sample(platform, kind):
    rep, picks, filt = _setup(platform)
    pairs = grid_pairs(rep, kind, 50, 0.0, picks, platform.T_W_B)
    rng = np.random.default_rng(3)
    pool = rng.choice(len(pairs.trajectories), 600, replace=False)
    fast = grid_filter(platform, FilterConfig(search=False))
    one = fast.filter_batch(*([getattr(pairs, a)[i] for i in pool] for a in ("trajectories", "closing", "synergies")))
    hard = [int(i) for i, v in zip(pool, one, strict=True) if v.check in ("joint_jump", "self_collision")]
    sample = sorted(set(hard[: PAIRS // 2]) | set(int(i) for i in pool[-(PAIRS - len(hard[: PAIRS // 2])) :]))
    trajs = [pairs.trajectories[i] for i in sample]
    closing = [pairs.closing[i] for i in sample]
    syn = [pairs.synergies[i] for i in sample]
    out = compare(filt, trajs, closing, syn, range(len(sample)))
    assert out["false_accepts"] == [], out["false_accepts"]  # a release blocker
    assert out["reference_errors"] == [], out["reference_errors"]  # the reference's own paths replay
    assert out["false_rejects"] == [], out["false_rejects"]
    assert out["agree"] >= len(sample) // 2  # the reference works (its misses are the filter's re-checked paths)


def test_the_judge_catches_a_bad_path(platform):
    """The replay is not a rubber stamp: a valid path passes it, and the same path with a jump, a configuration off
    the waypoint, or a joint beyond its limit does not."""
    rep, picks, filt = _setup(platform)
    t = rep.trajectories[int(picks[0])]
    T = t.tcp_poses
    v = filt.filter_batch([T], [t.closing_index], [t.synergy])[0]
    assert v.feasible, "the training pose itself must be feasible"
    q, idx = v.q, v.waypoints
    judge = Judge(filt)
    assert judge.replay(T, t.closing_index, t.synergy, q, idx) == ""
    off = q.copy()
    off[len(q) // 2] += 0.01
    assert "missed" in judge.replay(T, t.closing_index, t.synergy, off, idx)
    jump = q.copy()
    jump[len(q) // 2 :, 0] += 0.7
    assert "jump" in judge.replay(T, t.closing_index, t.synergy, jump, idx)
    beyond = q.copy()
    beyond[-1, 0] = platform.limits.upper[0] + 0.1
    assert judge.replay(T, t.closing_index, t.synergy, beyond, idx) != ""


def test_the_stratified_estimate_partitions_the_grid(platform):
    """bench/filter.py's estimate: the strata (accepted, certainly out of reach, other rejected) partition the pairs,
    the samples come from their strata, and the weighted rates follow from the counts."""
    rep, picks, filt = _setup(platform)
    pairs = grid_pairs(rep, "translation", 6, 0.0, picks, platform.T_W_B)
    verdicts = filt.filter_batch(pairs.trajectories, pairs.closing, pairs.synergies)
    out = stratified(filt, pairs.trajectories, pairs.closing, pairs.synergies, verdicts, n=2)
    assert out["accepted"] == sum(v.feasible for v in verdicts)
    assert out["accepted"] + out["certainly_out_of_reach"] + out["rejected_other"] == out["pairs"] == len(verdicts)
    assert out["accepted_sample"] == min(2, out["accepted"]) and out["rejected_sample"] == min(2, out["rejected_other"])
    assert out["false_accepts"] == [] and out["reference_errors"] == []
    expected = len(out["false_rejects"]) / max(1, out["rejected_sample"]) * out["rejected_other"] / out["pairs"]
    assert out["false_reject_rate"] == pytest.approx(expected)
    assert out["agreement"] == pytest.approx(1 - out["false_reject_rate"])

"""The branch search's shortcuts give the verdicts of the plain computation: the compiled beam selection against
the rule written out in numpy, the motions remembered per scene (and the first waypoint's IK solved once per row)
against judging every motion afresh, a whole path's remembered check against the filter's own collision pass, and
the probe's sequential restarts against one descent per seed."""

from __future__ import annotations

import numpy as np
import pytest

from qdgrasp.platforms import available, load_platform
from qdgrasp.skills.grasp import feasibility
from qdgrasp.skills.grasp.experiment import grid_filter, grid_pairs
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter, FilterConfig
from qdgrasp.skills.grasp.feasible import adapt_to_hypotheses
from qdgrasp.skills.grasp.repertoire import find_repertoire
from qdgrasp.skills.grasp.scene import OBJECT, collision_scene

MUG = [p for p in available() if (load_platform(p).folder / "repertoires" / "mug.npz").exists()]


def _plain_select(Q, owner, blocked, beam, tol) -> np.ndarray:
    """The selection rule, one trajectory at a time: in order, a candidate within ``tol`` of any earlier one of its
    trajectory (blocked nodes first, duplicates included) is dropped; of the rest the first ``beam`` are kept."""
    nb = 0 if blocked is None else len(blocked[1])
    if nb:
        Q, owner = np.vstack([blocked[0], Q]), np.concatenate([blocked[1], owner])
    keep = []
    for o in np.unique(owner):
        members = np.flatnonzero(owner == o)
        kept = 0
        for a, i in enumerate(members):
            earlier = Q[members[:a]]
            if len(earlier) and (np.abs(earlier - Q[i]).max(axis=1) <= tol).any():
                continue
            if i >= nb:
                if kept < beam:
                    keep.append(i)
                kept += 1
    return np.sort(np.array(keep, int)) - nb


def test_compiled_beam_selection_follows_the_rule():
    rng = np.random.default_rng(1)
    for trial in range(200):
        cfg = FilterConfig(beam=int(rng.integers(1, 10)), same_branch=float(rng.choice([0.05, 0.3, 1.0])))
        search = feasibility._BranchSearch.__new__(feasibility._BranchSearch)
        search.cfg = cfg
        N = int(rng.integers(0, 120))
        Q = rng.normal(0, 0.5, (N, 7))
        Q[rng.random(N) < 0.3] = Q[0] if N else 0  # exact repeats
        owner = rng.integers(0, 8, N)
        blocked = None
        if N and rng.random() < 0.5:
            k = int(rng.integers(1, 15))
            blocked = (rng.normal(0, 0.5, (k, 7)), rng.integers(0, 8, k))
        want = _plain_select(Q, owner, blocked, cfg.beam, cfg.same_branch)
        assert np.array_equal(search._select(Q, owner, blocked), want), f"trial {trial}"


class _Forgetful(dict):
    """A memo that never answers: every motion judged afresh, every first-waypoint IK solved again."""

    def __contains__(self, key) -> bool:
        return False

    def get(self, key, default=None):
        return default


def _forgetful_search(monkeypatch):
    init = feasibility._BranchSearch.__init__

    def forgetting(self, *a, **k):
        init(self, *a, **k)
        self.edges, self.first = _Forgetful(), _Forgetful()

    monkeypatch.setattr(feasibility._BranchSearch, "__init__", forgetting)


def _same(a, b) -> bool:
    if (a.feasible, a.check, a.waypoint, a.reason, a.closing) != (b.feasible, b.check, b.waypoint, b.reason, b.closing):
        return False
    return (a.q is None) == (b.q is None) and (
        a.q is None or (np.array_equal(a.q, b.q) and (a.waypoints == b.waypoints).all())
    )


@pytest.mark.parametrize("platform_name", MUG)
@pytest.mark.parametrize("kind", ["translation", "random_rotation"])
def test_remembered_motions_give_the_verdicts_of_judging_every_motion(monkeypatch, platform_name, kind):
    """On a grid sample rich in what the fast pass rejects (so the search, its backtracking and its collision-pruned
    second run all work), the verdicts, reasons and joint paths equal those with nothing remembered."""
    p = load_platform(platform_name)
    rep = find_repertoire(p, "mug")
    picks = np.random.default_rng(0).choice(len(rep), size=5, replace=False)
    pairs = grid_pairs(rep, kind, 50, 0.0, picks, p.T_W_B)
    pool = np.random.default_rng(5).choice(len(pairs.trajectories), 400, replace=False)
    args = [[getattr(pairs, a)[i] for i in pool] for a in ("trajectories", "closing", "synergies")]
    fast = grid_filter(p, FilterConfig(search=False)).filter_batch(*args)
    rejected = [j for j, v in enumerate(fast) if not v.feasible and "beyond reach" not in v.reason]
    sample = sorted(set(rejected[:40]) | set(range(10)))
    args = [[a[j] for j in sample] for a in args]
    remembered = grid_filter(p).filter_batch(*args)
    _forgetful_search(monkeypatch)
    afresh = grid_filter(p).filter_batch(*args)
    assert all(_same(a, b) for a, b in zip(remembered, afresh, strict=True))
    recovered = sum(v.feasible and not fast[j].feasible for j, v in zip(sample, remembered, strict=True))
    assert recovered > 0, "the sample must exercise the search"


@pytest.mark.parametrize("platform_name", MUG)
def test_remembered_motions_with_the_object_under_several_poses(monkeypatch, platform_name):
    """The mission's case: the object in the scene (finger contact allowed from the closing waypoint on), several
    pose hypotheses in one batch (the motions remembered per pose), the search on what the fast pass rejects."""
    p = load_platform(platform_name)
    rep = find_repertoire(p, "mug")
    poses = [rep.T_W_Osim]
    for dx, dy, a in ((0.05, 0.25, 0.4), (-0.25, -0.3, 1.5)):  # the second needs other IK branches
        T = np.eye(4)
        T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
        T[:2, 3] = dx, dy
        poses.append(T @ rep.T_W_Osim)
    adapted = adapt_to_hypotheses(rep, np.array(poses))
    picks = list(adapted.indices)[:40]
    traj = [adapted.tcp[h][k] for h in range(len(poses)) for k in range(len(picks))]
    closing = [rep.trajectories[picks[k]].closing_index for _ in poses for k in range(len(picks))]
    syn = [rep.trajectories[picks[k]].synergy for _ in poses for k in range(len(picks))]
    object_poses = np.repeat(adapted.poses[: len(poses)], len(picks), axis=0)

    def run():
        f = FeasibilityFilter(p, collision_scene(p, 0.0, "mug", adapted.best), OBJECT)
        return f.filter_batch(traj, closing, syn, q_seed=p.home, object_poses=object_poses)

    remembered = run()
    _forgetful_search(monkeypatch)
    afresh = run()
    assert all(_same(a, b) for a, b in zip(remembered, afresh, strict=True))
    assert any("branch search" in v.reason for v in remembered), "the sample must exercise the search"


@pytest.mark.parametrize("platform_name", MUG)
def test_a_paths_remembered_check_is_the_filters_collision_pass(platform_name):
    """``path_free`` (motions already judged taken as judged) against ``_collisions`` on the same paths: feasible
    paths, and the same paths bent into the table or the object, checked twice each (the second time from memory)."""
    p = load_platform(platform_name)
    rep = find_repertoire(p, "mug")
    adapted = adapt_to_hypotheses(rep, rep.T_W_Osim[None])
    f = FeasibilityFilter(p, collision_scene(p, 0.0, "mug", adapted.best), OBJECT, FilterConfig(search=False))
    picks = list(adapted.indices)[:30]
    traj = [adapted.tcp[0][k] for k in range(len(picks))]
    closing = [rep.trajectories[k].closing_index for k in picks]
    syn = [rep.trajectories[k].synergy for k in picks]
    verdicts = f.filter_batch(traj, closing, syn, q_seed=p.home)
    kept = [feasibility.compress(T, c, f.cfg) for T, c in zip(traj, closing, strict=True)]
    search = feasibility._BranchSearch(f, None, None, [c for _, c in kept], syn, p.home)
    rng = np.random.default_rng(2)
    outcomes = set()
    for _ in range(2):
        for b, v in enumerate(verdicts):
            if not v.feasible:
                continue
            bent = v.q.copy()
            bent[rng.integers(len(bent)) :] += rng.normal(0, 0.6, p.n_arm)  # often into the table or the mug
            for q in (v.q, np.clip(bent, p.limits.lower, p.limits.upper)):
                idx, close = kept[b]
                plain = f._collisions(q, idx, close, syn[b], name=False) is None
                assert search.path_free(b, q) == plain, f"trajectory {b}"
                outcomes.add(plain)
    assert outcomes == {True, False}


@pytest.mark.parametrize("platform_name", MUG)
def test_sequential_restarts_solve_what_one_descent_per_seed_solves(platform_name):
    """The probe: one call that tries the seeds in turn (stopping at the first that converges) succeeds exactly
    where some seed's own descent does."""
    p = load_platform(platform_name)
    kin = p.kinematics()
    rng = np.random.default_rng(4)
    q = rng.uniform(kin.lower, kin.upper, (60, kin.n))
    T, _ = kin.chain.fk_jacobian(q)
    T[30:, :3, 3] += rng.normal(0, 0.4, (30, 3))  # half of them moved, some out of reach
    start, count = 8, 6
    seeds = kin.seeds[start : start + count]
    each = kin.ik_batch(
        np.repeat(T, count, axis=0), np.tile(seeds, (len(T), 1)), restarts=0, local=False, checked=True, iterations=60
    )
    turn = kin.ik_batch(
        T, seeds[0], restarts=count - 1, first_restart=start + 1, local=False, checked=True, iterations=60
    )
    want = each.success.reshape(len(T), count).any(axis=1)
    assert np.array_equal(turn.success, want)
    assert 0 < want.sum() < len(T)

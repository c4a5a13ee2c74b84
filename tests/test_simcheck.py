"""The simulation check before execution: candidates replayed in a physics copy of the perceived scene."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import shipped_repertoire

from qdgrasp.platforms import load_platform
from qdgrasp.skills.grasp.feasible import adapt_to_hypotheses, find_candidates
from qdgrasp.skills.grasp.flow import Candidates
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.simcheck import PhysicsCopy, check_candidates, enabled, parse_tolerance, tolerance_poses
from qdgrasp.skills.tree import Failure


@pytest.fixture(scope="module")
def scene():
    name, path = shipped_repertoire("mug")
    platform = load_platform(name)
    rep = Repertoire.load(path)
    T = rep.T_W_Osim.copy()
    T[:2, 3] += [0.03, -0.04]
    cands = find_candidates(platform, rep, adapt_to_hypotheses(rep, T[None]), platform.home, 0.0, "robust", 5)
    copy = PhysicsCopy(platform, rep.object, 0.0)
    yield rep, cands, copy
    copy.close()


def test_the_check_stops_at_the_first_grasp_and_keeps_it_first(scene):
    rep, cands, copy = scene
    kept, results = check_candidates(copy, rep, cands, 3)
    assert results and (results[-1].success or len(results) == 3)
    assert all(not r.success for r in results[:-1])  # checked in order until one grasps
    assert set(kept.indices) == set(cands.indices) - {r.index for r in results if not r.success}
    if results[-1].success:
        assert kept.indices[0] == results[-1].index and kept.pose is not None


def test_grasps_at_a_pose_the_object_is_not_at_fail_the_check(scene):
    rep, cands, copy = scene
    far = np.array(cands.pose)
    far[:2, 3] += [0.0, 0.25]  # the scene as perceived puts the mug 25 cm from where the trajectories go
    kept, results = check_candidates(copy, rep, Candidates(cands.object, far, cands.items), 2)
    assert len(results) == 2 and not any(r.success for r in results)
    assert kept.indices == cands.indices[2:]


def test_auto_is_on_in_simulation_worlds_only():
    assert enabled(SimpleNamespace(world=object()), "auto") and not enabled(SimpleNamespace(world=None), "auto")
    assert enabled(SimpleNamespace(world=None), "on") and not enabled(SimpleNamespace(world=object()), "off")
    with pytest.raises(Failure) as exc:
        enabled(SimpleNamespace(world=None), "sometimes")
    assert exc.value.code == "bad_input"


def test_tolerance_poses_surround_the_estimate():
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.1, 0.02]
    poses = tolerance_poses(T, 10.0, 5.0)
    assert len(poses) == 4 and tolerance_poses(T, 0.0, 0.0) == []
    for P in poses:
        assert np.linalg.norm(P[:3, 3] - T[:3, 3]) == pytest.approx(0.010)
        assert np.degrees(np.arccos(P[0, 0])) == pytest.approx(5.0) and P[2, 3] == T[2, 3]
    assert {tuple(np.sign(np.round(P[:2, 3] - T[:2, 3], 6))) for P in poses} == {(1, 0), (-1, 0), (0, 1), (0, -1)}
    for bad in ("10", "a,b", "-1,5"):
        with pytest.raises(Failure) as exc:
            parse_tolerance(bad)
        assert exc.value.code == "bad_input"


def test_a_tolerance_fails_a_grasp_that_holds_only_where_the_object_is_estimated(scene):
    rep, cands, copy = scene
    _, plain = check_candidates(copy, rep, cands, 3)
    passed = [r.index for r in plain if r.success]
    if not passed:
        pytest.skip("no candidate grasps at this pose")
    one = Candidates(cands.object, cands.pose, tuple(c for c in cands.items if c.index == passed[0]))
    _, exact = check_candidates(copy, rep, one, 1, tolerance=(0.0, 0.0))
    assert exact[0].success  # no tolerance: the check as before
    _, wide = check_candidates(copy, rep, one, 1, tolerance=(60.0, 30.0))  # the mug 6 cm off: nothing holds it
    assert not wide[0].success and "off the estimate" in wide[0].reason

"""The Filter stage's shortcuts give what checking everything gives: the pose hypotheses in one batch (the object
moved per hypothesis for the collision checks) against one batch per hypothesis, and the lazy support count (the
alternative hypotheses checked only as far as the first ``keep`` need) against every feasible trajectory checked
under every hypothesis."""

from __future__ import annotations

import numpy as np
import pytest

from qdgrasp.errors import KinematicsError
from qdgrasp.platforms import available, load_platform
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter, FilterConfig
from qdgrasp.skills.grasp.feasible import adapt_to_hypotheses, feasible_at, find_candidates
from qdgrasp.skills.grasp.repertoire import find_repertoire
from qdgrasp.skills.grasp.scene import OBJECT, collision_scene
from qdgrasp.skills.grasp.select import rank

MUG = [p for p in available() if (load_platform(p).folder / "repertoires" / "mug.npz").exists()]


def _hypotheses(rep) -> np.ndarray:
    """The training pose, then poses turned about the world's z and moved (x, y, yaw): far enough apart that the
    support differs between trajectories on both arms."""
    out = [rep.T_W_Osim]
    for x, y, a in ((-0.2, 0.35, 0.0), (0.0, 0.3, 0.0), (0.2, 0.0, 1.5), (-0.3, -0.2, 0.0)):
        T = np.eye(4)
        T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
        T[:2, 3] = x, y
        out.append(T @ rep.T_W_Osim)
    return np.array(out)


@pytest.fixture(params=MUG)
def mission_filter(request):
    p = load_platform(request.param)
    rep = find_repertoire(p, "mug")
    adapted = adapt_to_hypotheses(rep, _hypotheses(rep))
    fast = FeasibilityFilter(p, collision_scene(p, 0.0, "mug", adapted.best), OBJECT, FilterConfig(search=False))
    return p, rep, adapted, fast


def test_hypotheses_in_one_batch_give_the_verdicts_of_one_batch_per_hypothesis(mission_filter):
    p, rep, adapted, fast = mission_filter
    picks = list(adapted.indices)
    batched = feasible_at(fast, rep, adapted, picks, q_seed=p.home)
    for h in range(len(adapted)):
        fast.checker.move(OBJECT, adapted.poses[h])
        one = fast.filter_batch(
            [adapted.tcp[h][k] for k in picks],
            [rep.trajectories[k].closing_index for k in picks],
            [rep.trajectories[k].synergy for k in picks],
            q_seed=p.home,
        )
        assert [(v.feasible, v.check, v.waypoint) for v in one] == [
            (v.feasible, v.check, v.waypoint) for v in batched[h]
        ], f"hypothesis {h}"
    differ = {tuple((v.feasible, v.check, v.waypoint) for v in row) for row in batched}
    assert len(differ) > 1, "the object's pose must matter here"


def test_object_poses_are_refused_without_an_object_or_of_the_wrong_shape(mission_filter):
    p, rep, adapted, fast = mission_filter
    t = rep.trajectories[0]
    T = adapted.tcp[0][0]
    with pytest.raises(KinematicsError, match=r"object_poses must have shape \(1, 4, 4\)"):
        fast.filter_batch([T], [t.closing_index], [t.synergy], object_poses=np.eye(4))
    bare = FeasibilityFilter(p, collision_scene(p), cfg=FilterConfig(search=False))
    with pytest.raises(KinematicsError, match="no object_body"):
        bare.filter_batch([T], [t.closing_index], [t.synergy], object_poses=np.eye(4)[None])


@pytest.mark.parametrize("strategy", ["quality", "robust"])
@pytest.mark.parametrize("keep", [3, 10])
def test_lazy_support_ranks_as_checking_every_hypothesis(mission_filter, strategy, keep):
    p, rep, adapted, fast = mission_filter
    every = feasible_at(fast, rep, adapted, q_seed=p.home)
    F = np.zeros((len(adapted), len(rep)), bool)
    for h, row in enumerate(every):
        F[h, list(adapted.indices)] = [v.feasible for v in row]
    assert F[0].sum() >= keep, "enough feasible under the best hypothesis: no branch search in either"
    assert not F[:, F[0]].all(axis=0).all(), "support must differ between trajectories for the ranking to matter"
    cands = find_candidates(p, rep, adapted, p.home, strategy=strategy, keep=keep)
    assert [c.index for c in cands.items] == rank(rep, F, strategy, k=keep)
    for c in cands.items:  # the verdicts are the best hypothesis', as before
        assert c.verdict.feasible and c.verdict.reason == every[0][adapted.indices.index(c.index)].reason

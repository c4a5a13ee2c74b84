"""The feasibility filter on adapted repertoire trajectories: known verdicts, reasons, batched vs reference."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shipped_repertoire

from qdgrasp.errors import KinematicsError
from qdgrasp.platforms import load_platform
from qdgrasp.skills.grasp.adapt import adapt
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter, FilterConfig, motion_configs_many
from qdgrasp.skills.grasp.repertoire import Repertoire


@pytest.fixture(scope="module")
def setup():
    name, repertoire = shipped_repertoire("mug")
    p = load_platform(name)
    rep = Repertoire.load(repertoire, platform=name, obj="mug")
    checker = p.collision()
    checker.add_table(0.0)
    return p, rep, FeasibilityFilter(p, checker)


def _at(rep, x, y, z=None, yaw=0.0):
    T = rep.T_W_Osim.copy()
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T[:3, :3]
    T[0, 3], T[1, 3] = x, y
    if z is not None:
        T[2, 3] = z
    return T


def _verdicts(f, rep, T_W_O, ks):
    trajs = [adapt(rep.trajectories[k].tcp_poses, rep.T_W_Osim, T_W_O) for k in ks]
    return f.filter_batch(
        trajs, [rep.trajectories[k].closing_index for k in ks], [rep.trajectories[k].synergy for k in ks]
    )


def test_the_training_pose_in_front_of_the_robot_is_feasible(setup):
    p, rep, f = setup
    verdicts = _verdicts(f, rep, rep.T_W_Osim, range(10))
    assert sum(v.feasible for v in verdicts) >= 8
    v = next(v for v in verdicts if v.feasible)
    assert v.q.shape == (len(v.waypoints), p.n_arm) and np.all(f.kin.within_limits(v.q))
    k = verdicts.index(v)
    target = rep.trajectories[k].tcp_poses[v.waypoints]
    np.testing.assert_allclose(f.kin.fk(v.q)[:, :3, 3], target[:, :3, 3], atol=1e-3)


def test_out_of_reach_is_rejected_by_ik(setup):
    _, rep, f = setup
    for v in _verdicts(f, rep, _at(rep, 1.6, 0.0), range(5)):
        assert not v.feasible and v.check == "ik" and "no IK solution at waypoint" in v.reason


def test_on_top_of_the_base_is_rejected(setup):
    """The FR3 reaches behind itself (joint 1 spans +-157 degrees and it can bend backwards), so 'behind the base'
    is mostly feasible; an object where the base stands is not, whichever check catches it first."""
    _, rep, f = setup
    for v in _verdicts(f, rep, _at(rep, 0.0, 0.0), range(5)):
        assert not v.feasible and v.check in ("ik", "joint_jump", "self_collision") and "waypoint" in v.reason


def test_under_the_table_is_rejected_by_collision(setup):
    _, rep, f = setup
    verdicts = _verdicts(f, rep, _at(rep, 0.5, 0.0, z=-0.15), range(5))
    assert all(not v.feasible for v in verdicts)
    assert any(v.check == "environment_collision" and "table" in v.reason for v in verdicts)


def test_a_pose_forcing_a_branch_change_is_rejected_as_a_joint_jump(setup):
    """Turning the object about its axis turns the grasp with it, until a joint runs out of range mid-trajectory
    and no IK branch goes on without a jump (near the base, to its right)."""
    _, rep, f = setup
    jumps = []
    for yaw in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        jumps += [
            v for v in _verdicts(f, rep, _at(rep, 0.3, -0.4, yaw=yaw), range(len(rep))) if v.check == "joint_jump"
        ]
    assert jumps, "some orientation must force a branch change"
    assert all("rad on panda_joint" in v.reason and v.waypoint > 0 for v in jumps)
    loose = FeasibilityFilter(f.platform, f.checker, cfg=FilterConfig(max_joint_jump=10.0))
    assert loose.cfg.max_joint_jump > f.cfg.max_joint_jump  # the bound is the platform integrator's to tune


def test_no_trajectories_gives_no_verdicts(setup):
    assert setup[2].filter_batch([], [], []) == []


def test_a_nan_waypoint_is_refused_naming_trajectory_and_waypoint(setup):
    """Issue 12 item 9: a NaN pose compared as 'not moving' and was merged away, the trajectory then judged feasible."""
    _, rep, f = setup
    t = rep.trajectories[0]
    good = adapt(t.tcp_poses, rep.T_W_Osim, rep.T_W_Osim)
    assert f.filter_batch([good], [t.closing_index], [t.synergy])[0].feasible  # the same trajectory, intact
    bad = good.copy()
    bad[3, 0, 3] = np.nan
    with pytest.raises(KinematicsError, match="trajectory 1, waypoint 3: the pose contains NaN"):
        f.filter_batch([good, bad], [t.closing_index] * 2, [t.synergy] * 2)
    with pytest.raises(KinematicsError, match="waypoint 3"):
        f.filter_reference(bad, t.closing_index, t.synergy)
    sheared = good.copy()
    sheared[2, 0, 1] += 0.1
    with pytest.raises(KinematicsError, match="trajectory 0, waypoint 2: the pose is not a rigid transform"):
        f.filter_batch([sheared], [t.closing_index], [t.synergy])
    mirrored = good.copy()
    mirrored[4, :3, 0] *= -1  # orthonormal, but a reflection (det -1)
    with pytest.raises(KinematicsError, match="trajectory 1, waypoint 4: the pose is not a rigid transform"):
        f.filter_batch([good, mirrored], [t.closing_index] * 2, [t.synergy] * 2)
    projective = good.copy()
    projective[1, 3, 0] = 1e-6
    with pytest.raises(KinematicsError, match="trajectory 0, waypoint 1: the pose is not a rigid transform"):
        f.filter_batch([projective], [t.closing_index], [t.synergy])
    infinite = good.copy()
    infinite[2, 1, 1] = -np.inf
    with pytest.raises(KinematicsError, match="trajectory 0, waypoint 2: the pose contains NaN or inf"):
        f.filter_batch([infinite], [t.closing_index], [t.synergy])
    with pytest.raises(KinematicsError, match="closing index"):
        f.filter_batch([good], [len(good)], [t.synergy])
    with pytest.raises(KinematicsError, match="unknown synergy"):
        f.filter_batch([good], [t.closing_index], ["no_such_synergy"])


def test_the_branch_search_rescues_what_one_branch_cannot(setup):
    """Near the base the warm-started branch jumps or collides where another IK branch passes: the fast pass alone
    rejects such pairs, the search finds a path, and that path passes the filter's checks again."""
    p, rep, f = setup
    fast = FeasibilityFilter(p, f.checker, cfg=FilterConfig(search=False))
    ks = range(10)
    poses = [_at(rep, x, y, yaw=yaw) for x in (0.25, 0.35) for y in (-0.3, 0.3) for yaw in (0.0, 1.5, 3.0)]
    rescued = []
    for T in poses:
        for k, a, b in zip(ks, _verdicts(fast, rep, T, ks), _verdicts(f, rep, T, ks), strict=True):
            assert b.feasible or not a.feasible  # the search only adds
            if b.feasible and not a.feasible:
                rescued.append((T, k, a, b))
    assert rescued, "no pair rescued by the branch search"
    assert {a.check for *_, a, _ in rescued} <= {"joint_jump", "self_collision", "environment_collision", "ik"}
    for T, k, _, b in rescued:
        assert b.reason == "feasible (branch search)" and np.all(f.kin.within_limits(b.q))
        assert np.abs(np.diff(b.q, axis=0)).max() <= f.cfg.max_joint_jump
        target = adapt(rep.trajectories[k].tcp_poses, rep.T_W_Osim, T)[b.waypoints]
        np.testing.assert_allclose(f.kin.fk(b.q)[:, :3, 3], target[:, :3, 3], atol=1e-3)


@pytest.mark.slow
def test_batched_and_reference_filters_agree(setup):
    _, rep, f = setup
    rng = np.random.default_rng(0)
    trajs, closing, syn = [], [], []
    for _ in range(2000):
        k = int(rng.integers(len(rep)))
        T = _at(rep, rng.uniform(-0.4, 0.4), rng.uniform(0.2, 0.9), yaw=rng.uniform(0, np.pi))
        trajs.append(adapt(rep.trajectories[k].tcp_poses, rep.T_W_Osim, T))
        closing.append(rep.trajectories[k].closing_index)
        syn.append(rep.trajectories[k].synergy)
    fast = FeasibilityFilter(f.platform, f.checker, cfg=FilterConfig(search=False))
    batch = fast.filter_batch(trajs, closing, syn)
    ref = [f.filter_reference(T, c, s) for T, c, s in zip(trajs, closing, syn, strict=True)]
    agree = np.mean([a.feasible == b.feasible for a, b in zip(batch, ref, strict=True)])
    assert agree >= 0.99  # the fast pass and its plain one-waypoint-at-a-time version
    assert any(v.feasible for v in batch) and not all(v.feasible for v in batch)
    searched = f.filter_batch(trajs, closing, syn)
    assert all(s.feasible for s, b in zip(searched, batch, strict=True) if b.feasible)  # the search only adds


def test_motions_sampled_together_are_each_path_sampled_alone():
    """``motion_configs_many`` (one pass for a batch) against the sampling written out segment by segment: the
    first waypoint, then each motion in ceil(largest joint step / step) equal parts (at least one), ending on its
    waypoint; paths of one waypoint and motions that do not move included."""
    rng = np.random.default_rng(3)
    step = 0.05
    paths = [rng.uniform(-0.3, 0.3, (m, 7)).cumsum(axis=0) for m in (1, 2, 5, 9)]
    paths[2][3] = paths[2][2]  # a motion that does not move
    for q, (configs, owner) in zip(paths, motion_configs_many(paths, step), strict=True):
        want, lead = [q[0]], [0]
        for i in range(1, len(q)):
            n = max(1, int(np.ceil(np.abs(q[i] - q[i - 1]).max() / step)))
            want += [q[i - 1] + (q[i] - q[i - 1]) * (j / n) for j in range(1, n + 1)]
            lead += [i] * n
        np.testing.assert_allclose(configs, np.array(want), atol=1e-12)
        np.testing.assert_array_equal(owner, lead)
        assert np.abs(np.diff(configs, axis=0)).max(initial=0) <= step + 1e-12
    assert motion_configs_many([], step) == []

"""Approach planning (real OMPL, real toppra, the real collision checker) on every platform."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from conftest import PLATFORMS

from qdgrasp.errors import QDGraspError
from qdgrasp.platforms.trajectory import check_trajectory
from qdgrasp.skills.grasp import plan
from qdgrasp.skills.grasp.plan import PlanningError, densify, plan_approach, plan_joint_path, time_parameterize


def _scene(platform):
    """A checker with the table, and a collision-free goal 0.1 m forward, left and down of home's TCP."""
    kin = platform.kinematics()
    T = kin.fk(platform.home)
    T[:3, 3] += [0.1, 0.1, -0.1]
    goal = kin.ik(T, platform.home)
    assert goal.success
    checker = platform.collision()
    checker.add_table(0.0)
    return checker, kin, platform.home, goal.q


def _straight_collides(checker, q0, q1) -> bool:
    return any(checker.in_collision(q) for q in densify(np.stack([q0, q1]), 0.005))


def _block_straight_line(checker, kin, q0, q1) -> None:
    """A 3 cm box that the straight segment hits and the ends do not (found by seeded search near the midpoint)."""
    mid = kin.fk(0.5 * (q0 + q1))[:3, 3]
    rng = np.random.default_rng(0)
    checker.add_box("box", [0.03] * 3, np.eye(4))
    for _ in range(500):
        T = np.eye(4)
        T[:3, 3] = mid + rng.uniform(-0.15, 0.15, 3)
        checker.move("box", T)
        if not checker.in_collision(q0) and not checker.in_collision(q1) and _straight_collides(checker, q0, q1):
            return
    pytest.fail("no box position blocks the straight segment but leaves its ends free")


def _cage_goal(checker, center, q_start, q_goal) -> None:
    """Six 2 cm walls around the goal TCP that enclose some links at the goal (links crossing a wall are exempt).

    A link inside the cage at the goal (touching its interior, not its walls) and outside at the start must cross a
    wall: no path exists.
    """
    for h in (0.06, 0.08, 0.10):
        walls = []
        for axis in range(3):
            for sign in (-1, 1):
                size = np.full(3, 2 * h + 0.02)
                size[axis] = 0.02
                T = np.eye(4)
                T[:3, 3] = center
                T[axis, 3] += sign * h
                walls.append((f"cage_{axis}{sign:+d}", size, T))
        T = np.eye(4)
        T[:3, 3] = center
        checker.add_box("interior", [2 * h - 0.02] * 3, T)
        inside_goal = {a for a, b in checker.check(q_goal).environment_pairs if b == "interior"}
        inside_start = {a for a, b in checker.check(q_start).environment_pairs if b == "interior"}
        checker.remove("interior")
        for name, size, T in walls:
            checker.add_box(name, size, T)
        crossing = {a for a, b in checker.check(q_goal).environment_pairs}
        for name, *_ in walls:
            checker.remove(name)
        if inside_goal - crossing and not (inside_goal - crossing) & inside_start:
            for name, size, T in walls:
                checker.add_box(name, size, T, ignore_links=crossing)
            if not checker.in_collision(q_start) and not checker.in_collision(q_goal):
                return
            for name, *_ in walls:
                checker.remove(name)
    pytest.fail("no cage size encloses a link at the goal and leaves start and goal free")


def test_straight_segment_is_returned_without_ompl(platform, monkeypatch):
    checker, _, q0, q1 = _scene(platform)
    monkeypatch.setattr(plan, "_ompl_path", lambda *a, **k: pytest.fail("OMPL called for a free straight segment"))
    start = time.perf_counter()
    path = plan_joint_path(checker, q0, q1)
    assert time.perf_counter() - start < 0.25  # ~50 collision checks: a few ms
    assert path.shape == (2, platform.n_arm)
    assert np.array_equal(path[0], q0) and np.array_equal(path[1], q1)
    traj = time_parameterize(path, platform.limits)
    check_trajectory(traj, platform.arm_joints, platform.limits, q_measured=q0)
    assert np.array_equal(traj.q[-1], q1) and not np.any(traj.dq[[0, -1]])


def test_plans_around_a_box_on_the_straight_line(platform):
    checker, kin, q0, q1 = _scene(platform)
    _block_straight_line(checker, kin, q0, q1)
    assert _straight_collides(checker, q0, q1)
    path = plan_joint_path(checker, q0, q1, seed=0)
    assert len(path) >= 3
    assert np.array_equal(path[0], q0) and np.array_equal(path[-1], q1)
    assert np.all(platform.limits.contains(path))
    dense = densify(path, 0.005)  # finer than the planner's own check
    assert not any(checker.in_collision(q) for q in dense), "planned path collides"

    traj = plan_approach(checker, q0, q1, platform.limits, seed=0)
    check_trajectory(traj, platform.arm_joints, platform.limits, q_measured=q0)
    assert traj.t[0] == 0.0 and np.array_equal(traj.q[0], q0) and np.array_equal(traj.q[-1], q1)
    _, q_timed, _ = traj.dense(0.004)  # what a driver executes stays on the checked path
    assert not any(checker.in_collision(q) for q in q_timed), "timed trajectory leaves the checked path"


def test_same_seed_same_path(platform):
    checker, kin, q0, q1 = _scene(platform)
    _block_straight_line(checker, kin, q0, q1)
    a = plan_joint_path(checker, q0, q1, seed=3)
    plan_joint_path(checker, q0, q1, seed=4)  # OMPL's global RNG state in between does not matter
    b = plan_joint_path(checker, q0, q1, seed=3)
    assert np.array_equal(a, b)


def test_start_or_goal_in_collision_is_refused_with_the_reason(platform):
    checker, kin, q0, _ = _scene(platform)
    T = kin.fk(q0)
    T[:3, 3] = [0.45, 0.0, 0.30]
    above = kin.ik(T, q0)
    T[:3, 3] = [0.45, 0.0, -0.05]  # the hand 5 cm into the table
    below = kin.ik(T, above.q)
    assert above.success and below.success and checker.in_collision(below.q)
    with pytest.raises(PlanningError, match=r"start configuration is in collision \(.*table"):
        plan_joint_path(checker, below.q, q0)
    with pytest.raises(PlanningError, match=r"goal configuration is in collision \(.*table"):
        plan_joint_path(checker, q0, below.q)


def test_a_hand_stopped_against_the_object_backs_out_before_planning(platform):
    # The arm stopped with its hand against the object it reached for (a perception error, a contact): planning from
    # there starts by drawing the TCP back along its approach axis, out of the contact; nothing else may be touched.
    checker, kin, home, _ = _scene(platform)
    T = kin.fk(home)
    T[:3, 3] = [0.45, 0.0, 0.25]
    touching = kin.ik(T, home)
    assert touching.success

    def slab(near: float) -> np.ndarray:  # a 20 x 20 x 4 cm slab across the approach, its face `near` m ahead
        box = T.copy()
        box[:3, 3] += (near + 0.02) * T[:3, 2]
        return box

    near = 0.3
    checker.add_box("object", [0.2, 0.2, 0.04], slab(near))
    while not checker.in_collision(touching.q):  # brought in until the hand touches it
        near -= 0.005
        checker.move("object", slab(near))
    checker.move("object", slab(near - 0.01))  # then 1 cm into the hand
    report = checker.check(touching.q)
    assert report.in_collision and not report.self_pairs
    assert {body for _, body in report.environment_pairs} == {"object"}
    path = plan_joint_path(checker, touching.q, home)
    assert np.array_equal(path[0], touching.q) and np.array_equal(path[-1], home)
    out = plan.back_out(checker, touching.q)
    assert len(out) >= 2 and not checker.in_collision(out[-1]) and checker.in_collision_batch(out[:-1]).all()
    drawn = [kin.fk(q)[:3, 3] - T[:3, 3] for q in out]
    along = [d @ T[:3, 2] for d in drawn]
    assert np.all(np.diff(along) < 0) and -along[-1] <= plan.BACK_OUT + 1e-6  # back along the approach, bounded
    assert max(np.linalg.norm(d - a * T[:3, 2]) for d, a in zip(drawn, along, strict=True)) < 1e-3  # on the axis
    # a box that swallows the hand: no way back out of it, refused with the reason
    checker.remove("object")
    checker.add_box("object", [0.25, 0.25, 0.25], slab(-0.15))
    with pytest.raises(PlanningError, match=r"start configuration is in collision \(.*object"):
        plan_joint_path(checker, touching.q, home)


def test_bad_inputs_are_refused(platform):
    checker, _, q0, q1 = _scene(platform)
    out = q1.copy()
    out[0] = platform.limits.upper[0] + 0.1
    with pytest.raises(PlanningError, match=f"goal is outside the joint limits: {platform.arm_joints[0]}"):
        plan_joint_path(checker, q0, out)
    with pytest.raises(PlanningError, match="shape"):
        plan_joint_path(checker, q0[:-1], q1)
    with pytest.raises(PlanningError, match="unknown planner 'rrt'; available: "):
        plan_joint_path(checker, q0, q1, planner="rrt")
    with pytest.raises(PlanningError, match="scale"):
        time_parameterize(np.stack([q0, q1]), platform.limits, scale=1.5)
    assert issubclass(PlanningError, QDGraspError)


def test_enclosed_goal_fails_within_the_time_limit(platform):
    checker, kin, q0, q1 = _scene(platform)
    _cage_goal(checker, kin.fk(q1)[:3, 3], q0, q1)
    start = time.perf_counter()
    with pytest.raises(PlanningError, match=r"no collision-free path found by rrtconnect within 0.3 s"):
        plan_joint_path(checker, q0, q1, time_limit=0.3)
    assert time.perf_counter() - start < 2.0  # 0.3 s of search, no retry on a timeout


def test_dense_recheck_failure_replans_once_then_raises(platform, monkeypatch):
    checker, kin, q0, q1 = _scene(platform)
    _block_straight_line(checker, kin, q0, q1)
    calls = []

    def tunnelling_planner(checker, q0, q1, time_limit, seed, planner, step):
        calls.append((seed, step))
        return np.stack([q0, q1])  # straight through the box

    monkeypatch.setattr(plan, "_ompl_path", tunnelling_planner)
    with pytest.raises(PlanningError, match=r"collides on the dense re-check twice \(.*box"):
        plan_joint_path(checker, q0, q1, seed=7)
    assert calls == [(7, plan.DENSE_STEP), (8, plan.DENSE_STEP / 2)]


@pytest.mark.parametrize("name", ["rrtstar", "prm"])
def test_other_planners_through_ompl(name):
    """Wiring only, on a free scene: RRT* finds no first solution around the box within seconds (docs/planning.md)."""
    from qdgrasp.platforms import load_platform

    platform = load_platform(PLATFORMS[0])
    checker, _, q0, q1 = _scene(platform)
    path = plan._ompl_path(checker, q0, q1, 0.3, 0, name, plan.DENSE_STEP)
    assert np.array_equal(path[0], q0) and np.array_equal(path[-1], q1)
    assert not any(checker.in_collision(q) for q in densify(path, 0.005))


def test_time_parameterize_respects_scale_and_dt(platform):
    _, _, q0, q1 = _scene(platform)
    limits = platform.limits
    full = time_parameterize(np.stack([q0, q1]), limits)
    slow = time_parameterize(np.stack([q0, q1]), limits, scale=0.3, dt=0.02)
    scaled = replace(limits, velocity=0.3 * limits.velocity, acceleration=0.3 * limits.acceleration)
    check_trajectory(slow, platform.arm_joints, scaled)
    assert slow.duration > full.duration
    assert np.max(np.diff(slow.t)) <= 0.02 + 1e-9
    # a three-waypoint path with a repeated waypoint, and a path that does not move
    path = np.stack([q0, q1, q1, q0])
    traj = time_parameterize(path, limits, scale=0.5)
    check_trajectory(traj, platform.arm_joints, limits)
    assert np.array_equal(traj.q[-1], q0)
    still = time_parameterize(np.stack([q0, q0]), limits)
    assert still.duration > 0 and np.array_equal(still.q, np.stack([q0, q0]))

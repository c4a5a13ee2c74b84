"""Collision-free approach moves: a joint-space path (OMPL) and its rest-to-rest timing (toppra).

- The straight joint-space segment is tried first: most approaches are free, and it costs a few dozen collision
  checks instead of a sampling-based search with random detours.
- OMPL checks motions as the final re-check does (no joint moves more than ``DENSE_STEP`` between checks), and every
  returned path is re-checked so: with OMPL's default motion check, shortcut paths grazed obstacles between checks.
- The timing keeps the arm exactly on the checked straight segments: each segment is traversed with a quintic
  profile whose first and second derivatives vanish at the waypoints, so the arm comes to rest at each vertex instead
  of cutting the corner (a blend would leave the checked path). Shortcutting leaves few vertices, so this costs little.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from qdgrasp.errors import QDGraspError
from qdgrasp.platforms.collision import CollisionChecker
from qdgrasp.platforms.platform import JointLimits
from qdgrasp.platforms.trajectory import JointTrajectory, TrajectoryError, check_trajectory

PLANNERS = {"rrtconnect": og.RRTConnect, "rrtstar": og.RRTstar, "prm": og.PRM}
DENSE_STEP = 0.01  # rad: largest joint step between two checks of the final path
INTERPOLATE_STEP = 0.03  # rad (L2): spacing of the states that rope shortcutting may connect
GRID_STEP = 0.005  # rad: largest joint step between two toppra gridpoints (0.02 leaves the limits by ~15%)
MARGIN = 0.99  # toppra holds the limits at its gridpoints only: aim a little below them for the samples between


BACK_OUT = 0.08  # m: how far the hand may draw back along its approach axis out of a contact it stopped in
BACK_OUT_STEP = 0.005  # m between the back-out's poses
BACK_OUT_JUMP = 0.2  # rad: the most a joint may move between two of them


class PlanningError(QDGraspError):
    """No collision-free path, or no timing within the limits; the message says which and why."""


# -- paths ------------------------------------------------------------------------------------------------------------
def densify(path: np.ndarray, step: float = DENSE_STEP) -> np.ndarray:
    """The piecewise-linear ``path`` (K, n) resampled so that no joint moves more than ``step`` between rows."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    rows = [path[:1]]
    for a, b in itertools.pairwise(path):
        k = max(1, int(np.ceil(np.max(np.abs(b - a)) / step)))
        seg = a + np.linspace(0.0, 1.0, k + 1)[1:, None] * (b - a)
        seg[-1] = b  # waypoints stay exact
        rows.append(seg)
    return np.concatenate(rows)


def find_collision(checker: CollisionChecker, path: np.ndarray, step: float = DENSE_STEP) -> np.ndarray | None:
    """A colliding configuration on the densely resampled ``path``, or None if it is free.

    Checked coarse to fine (every 2^k-th sample first), like OMPL's own motion checker: a blocked motion is usually
    found after a few checks.
    """
    Q = densify(path, step)
    i = np.arange(1, len(Q) + 1)
    for q in Q[np.argsort(-(i & -i), kind="stable")]:  # i & -i: the largest power of 2 dividing i
        if checker.in_collision(q):
            return q
    return None


class _MotionValidator(ob.MotionValidator):
    """OMPL's motion check done as the final re-check does it (every ``step`` rad of the largest joint move).

    OMPL's default checks every fraction of the space's extent (L2): 0.002 of it is 0.026 rad on the FR3 and 0.058 rad
    on the UR5, and shortcut paths graze obstacles closely enough that 1 in 10 (FR3) to 5 in 10 (UR5) of them then
    failed the dense re-check. Checked alike, what the planner accepts the re-check accepts.
    """

    def __init__(self, si: ob.SpaceInformation, checker: CollisionChecker, step: float):
        super().__init__(si)
        self.checker, self.step, self.n = checker, step, checker.platform.n_arm

    def checkMotion(self, s1: ob.State, s2: ob.State) -> bool:
        return find_collision(self.checker, np.array([s1[0 : self.n], s2[0 : self.n]]), self.step) is None


def plan_joint_path(
    checker: CollisionChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    *,
    time_limit: float = 1.0,
    seed: int = 0,
    planner: str = "rrtconnect",
    step: float = DENSE_STEP,
) -> np.ndarray:
    """A collision-free joint path (K, n) whose first and last rows are exactly ``q_start`` and ``q_goal``.

    The straight segment (K=2) when it is free, else an OMPL plan within the platform's joint limits, shortcut, and
    re-checked with no joint moving more than ``step`` rad between checks (re-planned once with another seed and half
    the step if that fails). Repeatable for a ``seed`` with RRTConnect, which stops at its first solution; RRT* and
    PRM spend all of ``time_limit`` (PRM in threads), so their paths vary.
    """
    if planner not in PLANNERS:
        raise PlanningError(f"unknown planner '{planner}'; available: {sorted(PLANNERS)}")
    prefix = back_out(checker, q_start, step)  # the hand stopped against the object: out of the contact first
    q0 = _endpoint(checker, prefix[-1], "start")
    q1 = _endpoint(checker, q_goal, "goal")
    if find_collision(checker, np.stack([q0, q1]), step) is None:
        return np.vstack([prefix[:-1], [q0, q1]])
    for attempt in range(2):
        path = _ompl_path(checker, q0, q1, time_limit, seed + attempt, planner, step / 2**attempt)
        bad = find_collision(checker, path, step)
        if bad is None:
            return np.vstack([prefix[:-1], path])
    raise PlanningError(
        f"{checker.platform.name}: the {planner} path collides on the dense re-check twice "
        f"({checker.check(bad).reason}); try a smaller step (was {step} rad)"
    )


def back_out(checker: CollisionChecker, q: np.ndarray, step: float = DENSE_STEP) -> np.ndarray:
    """A joint path (K, n) from ``q`` out of a contact of the hand alone with an object (not the table): the TCP
    drawn back along its own z axis, the way a grasp comes in, at most ``BACK_OUT``, the rest of the robot clear of
    everything on the way (joints at most ``step`` apart between checks). A robot stopped against the object it
    reached for can plan from there again. ``q[None]`` when there is no such contact, or no way out of it."""
    q = np.asarray(q, dtype=float)
    if q.shape != (checker.platform.n_arm,) or not np.all(np.isfinite(q)) or not checker.in_collision(q):
        return q[None]  # the usual start: free (or malformed: _endpoint says why), one cheap check
    report = checker.check(q)  # every pair, named: only for a start in collision
    hand = checker.gripper_links()
    touched = {body for _, body in report.environment_pairs}
    only_hand = all(link in hand for link, _ in report.environment_pairs)
    if not touched or report.self_pairs or "table" in touched or not only_hand:
        return q[None]
    kin = checker.platform.kinematics()
    T0 = kin.fk(q)
    path = [q]
    for body in touched:
        checker.allow_contact(body, hand)
    try:  # the way back, the hand allowed to touch what it touches now
        for d in np.arange(1, round(BACK_OUT / BACK_OUT_STEP) + 1) * BACK_OUT_STEP:
            back = T0.copy()
            back[:3, 3] -= d * T0[:3, 2]
            res = kin.ik(back, path[-1], restarts=0)
            jump = np.abs(res.q - path[-1]).max() > BACK_OUT_JUMP  # another IK branch: not a small move back
            if not res.success or jump or find_collision(checker, np.stack([path[-1], res.q]), step) is not None:
                break
            path.append(res.q)
    finally:
        for body in touched:
            checker.allow_contact(body, hand, allowed=False)
    free = np.flatnonzero(~checker.in_collision_batch(np.array(path)))
    return np.array(path[: free[0] + 1]) if len(free) else q[None]


def _endpoint(checker: CollisionChecker, q: np.ndarray, what: str) -> np.ndarray:
    p = checker.platform
    q = np.asarray(q, dtype=float)
    if q.shape != (p.n_arm,) or not np.all(np.isfinite(q)):
        raise PlanningError(f"{p.name}: {what} must be a finite configuration of shape ({p.n_arm},); found {q.shape}")
    lo, hi = p.limits.lower, p.limits.upper
    for j in np.flatnonzero((q < lo) | (q > hi)):
        raise PlanningError(
            f"{p.name}: {what} is outside the joint limits: {p.arm_joints[j]} = {q[j]:.4f} "
            f"not in [{lo[j]:.4f}, {hi[j]:.4f}]"
        )
    if checker.in_collision(q):
        raise PlanningError(f"{p.name}: {what} configuration is in collision ({checker.check(q).reason})")
    return q


def _ompl_path(
    checker: CollisionChecker, q0: np.ndarray, q1: np.ndarray, time_limit: float, seed: int, planner: str, step: float
) -> np.ndarray:
    p, n = checker.platform, len(q0)
    if not (np.all(np.isfinite(p.limits.lower)) and np.all(np.isfinite(p.limits.upper))):
        raise PlanningError(f"{p.name}: planning needs finite joint limits; set arm.limits in platform.yaml")
    with _ompl_log(ou.LogLevel.LOG_NONE):
        # OMPL's RNGs take their seeds from one global generator: resetting it makes the next plan repeat. OMPL logs an
        # error when it is reset after first use (it still works) and ignores a seed of 0.
        ou.RNG.setSeed(int(seed) % (2**31 - 2) + 1)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i, (lo, hi) in enumerate(zip(p.limits.lower, p.limits.upper, strict=True)):
        bounds.setLow(i, float(lo))
        bounds.setHigh(i, float(hi))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    # in_collision returns a Python bool; np.bool_ would raise std::bad_cast inside solve()
    ss.setStateValidityChecker(lambda s: not checker.in_collision(np.array(s[0:n])))
    si = ss.getSpaceInformation()
    validator = _MotionValidator(si, checker, step)  # kept referenced until the plan is done
    si.setMotionValidator(validator)
    start, goal = space.allocState(), space.allocState()
    start[0:n], goal[0:n] = q0, q1
    ss.setStartAndGoalStates(start, goal)  # before setup(): setup() without them segfaults
    ss.setPlanner(PLANNERS[planner](si))
    with _ompl_log(ou.LogLevel.LOG_WARN):
        ss.setup()
        status = ss.solve(time_limit)
    if not ss.haveExactSolutionPath():
        raise PlanningError(
            f"{p.name}: no collision-free path found by {planner} within {time_limit} s ({status}); the goal may be "
            "unreachable from the start (enclosed, or beyond an obstacle), or needs a longer time_limit"
        )
    path = ss.getSolutionPath()
    simplifier = og.PathSimplifier(si)
    # iteration-bounded steps (not timed ones), so that the result is repeatable
    simplifier.reduceVertices(path)
    path.interpolate(int(np.ceil(path.length() / INTERPOLATE_STEP)) + 1)
    simplifier.ropeShortcutPath(path)
    simplifier.reduceVertices(path)
    Q = np.array([path.getState(k)[0:n] for k in range(path.getStateCount())], dtype=float)
    Q[0], Q[-1] = q0, q1
    return Q


@contextmanager
def _ompl_log(level: ou.LogLevel) -> Iterator[None]:
    previous = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(previous)


# -- timing -----------------------------------------------------------------------------------------------------------
def time_parameterize(
    path: np.ndarray, limits: JointLimits, *, scale: float = 1.0, dt: float | None = None
) -> JointTrajectory:
    """The time-optimal rest-to-rest trajectory along ``path`` (K, n) within ``scale`` x the velocity and
    acceleration limits (toppra), checked with ``check_trajectory`` before it is returned.

    The arm stops at every waypoint and follows the straight segments between them exactly. Samples are toppra's
    gridpoints, where its piecewise-constant path acceleration switches (a cubic sample interval across a switch can
    exceed the limit by half), plus extra ones so that none are more than ``dt`` apart.
    """
    path = np.atleast_2d(np.asarray(path, dtype=float))
    n = path.shape[1]
    if not 0.0 < scale <= 1.0:
        raise PlanningError(f"scale must be in (0, 1]; found {scale}")
    if n != len(limits.velocity) or not np.all(np.isfinite(path)):
        raise PlanningError(f"path must be finite with {len(limits.velocity)} joints per row; found {path.shape}")
    scaled = replace(limits, velocity=scale * limits.velocity, acceleration=scale * limits.acceleration)
    for what in ("velocity", "acceleration"):
        v = getattr(scaled, what)
        if not np.all(np.isfinite(v) & (v > 0)):
            raise PlanningError(f"{what} limits must be finite and positive for timing; found {v}")
    keep = np.r_[True, np.max(np.abs(np.diff(path, axis=0)), axis=1) > 1e-12]
    path = path[keep]  # toppra cannot time a segment of length 0
    if len(path) == 1:
        return JointTrajectory([0.0, dt or 0.01], np.stack([path[0]] * 2), np.zeros((2, n)))
    for step in (GRID_STEP, GRID_STEP / 4):  # a finer grid if the samples between gridpoints leave the limits
        try:
            traj = _toppra(path, scaled, step, dt).within(scaled.velocity, scaled.acceleration)  # Hermite overshoot
        except PlanningError:
            if len(path) != 2:
                raise
            # a straight rest-to-rest move: the synchronised trapezoid is exact (toppra's solver, rarely, is not)
            return JointTrajectory.linear(path[0], path[1], scaled.velocity, scaled.acceleration, scale=1.0)
        try:
            check_trajectory(traj, [f"joint {j}" for j in range(n)], scaled)
            return traj
        except TrajectoryError as e:
            error = e
    raise PlanningError(f"toppra's timing leaves the scaled limits ({error})")


def _toppra(path: np.ndarray, limits: JointLimits, grid_step: float, dt: float | None) -> JointTrajectory:
    gridpoints = np.concatenate(
        [[0.0]]
        + [
            np.linspace(i, i + 1, max(10, int(np.ceil(np.max(np.abs(b - a)) / grid_step))) + 1)[1:]
            for i, (a, b) in enumerate(itertools.pairwise(path))
        ]
    )
    v, a = MARGIN * limits.velocity, MARGIN * limits.acceleration
    constraints = [
        toppra.constraint.JointVelocityConstraint(np.c_[-v, v]),
        toppra.constraint.JointAccelerationConstraint(np.c_[-a, a]),
    ]
    algo = toppra.algorithm.TOPPRA(
        constraints, _RestPath(path), gridpoints=gridpoints, parametrizer="ParametrizeConstAccel"
    )
    timed = algo.compute_trajectory(0.0, 0.0)
    sd = algo.problem_data.sd_vec
    if timed is None or sd is None or np.any(sd[:-1] + sd[1:] <= 0):
        raise PlanningError(f"toppra found no timing for the {len(path)}-waypoint path within the limits")
    t = np.r_[0.0, np.cumsum(2 * np.diff(gridpoints) / (sd[:-1] + sd[1:]))]  # the gridpoints' times, as toppra's
    if dt is not None:
        extra = [np.linspace(t0, t1, int(np.ceil((t1 - t0) / dt)) + 1)[1:-1] for t0, t1 in itertools.pairwise(t)]
        t = np.unique(np.concatenate([t, *extra]))
    q = np.asarray(timed(t), dtype=float)
    dq = np.asarray(timed(t, 1), dtype=float)
    q[0], q[-1], dq[0], dq[-1] = path[0], path[-1], 0.0, 0.0
    return JointTrajectory(t, q, dq)


class _RestPath(toppra.interpolator.AbstractGeometricPath):
    """Straight segments between waypoints, segment i over s in [i, i+1] along ``10u^3 - 15u^4 + 6u^5``.

    Zero first and second derivatives at every waypoint: the joint acceleration is continuous there, so toppra's
    constraint at the waypoint's gridpoint holds on both sides (a cubic's jumps from one side to the other).
    """

    def __init__(self, waypoints: np.ndarray):
        self._w = waypoints
        self._d = np.diff(waypoints, axis=0)

    def __call__(self, path_positions, order: int = 0) -> np.ndarray:
        s = np.atleast_1d(np.asarray(path_positions, dtype=float))
        i = np.clip(np.floor(s).astype(int), 0, len(self._d) - 1)
        u = (s - i)[:, None]
        if order == 0:
            out = self._w[i] + (10 * u**3 - 15 * u**4 + 6 * u**5) * self._d[i]
        elif order == 1:
            out = (30 * u**2 - 60 * u**3 + 30 * u**4) * self._d[i]
        elif order == 2:
            out = (60 * u - 180 * u**2 + 120 * u**3) * self._d[i]
        else:
            raise ValueError(f"order {order} is not supported")
        return out if np.ndim(path_positions) else out[0]

    @property
    def dof(self) -> int:
        return self._w.shape[1]

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, len(self._d)], dtype=float)


def plan_approach(
    checker: CollisionChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    limits: JointLimits | None = None,
    *,
    scale: float = 1.0,
    dt: float | None = None,
    **plan_kw,
) -> JointTrajectory:
    """``plan_joint_path`` (``plan_kw``: time_limit, seed, planner, resolution) then ``time_parameterize`` within
    ``limits`` (default: the platform's)."""
    path = plan_joint_path(checker, q_start, q_goal, **plan_kw)
    return time_parameterize(path, checker.platform.limits if limits is None else limits, scale=scale, dt=dt)

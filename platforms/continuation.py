"""Continuations for ``Driver.splice``: from a running motion's splice point onto a joint path, within the limits.

The path (the re-adapted remaining waypoints) gets the project's time parameterisation, ``JointTrajectory.through``
(rest to rest, no stop at the via-points). Ruckig, an online jerk-limited time parameterisation, takes the arm from
the splice point's state (q, dq, ddq) onto that trajectory at one of its waypoints, arriving with the waypoint's
velocity and acceleration; the path's trajectory goes on from there. Ruckig's community version has no intermediate
waypoints, hence the join: the first waypoint reached *smoothly*, without any joint overshooting the span between
its start and the waypoint and turning back (a detour through free space the path does not show); if none is, the
one with the least overshoot.

Ruckig's curve is piecewise cubic (constant jerk per phase), so it is written exactly as a Hermite trajectory with a
knot at every phase boundary of every joint; the result is verified with ``check_trajectory`` as a stream under
way (what ``check_splice`` applies after the running motion's own, already checked, part), and rebuilt at a smaller
fraction of the limits if it fails (near a position limit ruckig, which knows none, can overshoot).

The join is the one part of a continuation nobody else checked for collisions (the path's waypoints come from the
caller's filter): ``collides``, given, is asked about the join's configurations (sampled every ``JOIN_STEP`` s, its
end excluded), their times after the splice point (a moving object is somewhere else at each) and the row of the
path the join ends on (the caller's filter may allow contact there: the fingers on the object at the closing
waypoint), and a join it names a collision for is refused with ``JoinCollides``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from qdgrasp.platforms.trajectory import JointTrajectory, SplicePoint, TrajectoryError, check_trajectory

#: candidate join waypoints tried (ruckig is ~20 us each)
MAX_JOINS = 60
#: overshoot (rad) below which a joint counts as not turning back
OVERSHOOT_SLACK = 1e-4
#: phase boundaries closer than this (s) are one knot
KNOT_MERGE = 1e-5
#: s between the join's configurations handed to ``collides`` (it checks densely between them)
JOIN_STEP = 0.02


class JoinCollides(TrajectoryError):
    """The continuation's join (from the splice point onto the path) runs into something."""


def continuation(
    platform,
    point: SplicePoint,
    path,
    scale: float = 0.5,
    collides: Callable[[np.ndarray, np.ndarray, int], str | None] | None = None,
) -> JointTrajectory:
    """A trajectory from ``point`` (t = 0 there) through the rows of ``path`` to rest at its last row, within
    ``scale`` of the platform's limits (ruckig also within ``scale`` of the jerk limits), that ``Driver.splice``
    accepts at ``point``; TrajectoryError if none is found within 4 tries at ever smaller fractions, JoinCollides if
    ``collides`` (configurations (N, n), their times (N,) s after ``point``, the row of ``path`` the join ends on ->
    what one hits, or None) names a collision on the join."""
    names, limits = platform.arm_joints, platform.limits
    period = 1.0 / float(platform.config.driver.command_rate)
    path = np.atleast_2d(np.asarray(path, float))
    if path.shape[1:] != (len(names),) or not np.isfinite(path).all():
        raise TrajectoryError(f"continuation path must be finite (M, {len(names)}); found shape {path.shape}")
    if point.dq is None or not np.isfinite(np.r_[point.q, point.dq]).all():
        raise TrajectoryError(f"splice point must have finite q and dq; found {point}")
    error = None
    for _ in range(4):
        try:
            traj = _build(point, path, limits, scale, collides)
            check_trajectory(traj, names, limits, period=period, from_hold=False)
            return traj
        except JoinCollides:
            raise
        except TrajectoryError as exc:
            error, scale = exc, scale * 0.6
    raise TrajectoryError(f"no continuation within the limits from t={point.t:.4f} s onto the path: {error}")


def _build(point: SplicePoint, path: np.ndarray, limits, scale: float, collides=None) -> JointTrajectory:
    rest = JointTrajectory.through(path, limits, scale=scale)
    n = rest.n
    otg, inp = Ruckig(n), InputParameter(n)
    inp.current_position, inp.current_velocity = point.q.tolist(), point.dq.tolist()
    inp.current_acceleration = (np.zeros(n) if point.ddq is None else np.asarray(point.ddq)).tolist()
    inp.max_velocity = (scale * limits.velocity).tolist()
    inp.max_acceleration = (scale * limits.acceleration).tolist()
    inp.max_jerk = (scale * limits.jerk).tolist()
    best = None  # (overshoot, k, ruckig trajectory)
    last = len(rest.t) - 1
    for k in [*range(1, min(last, MAX_JOINS) + 1), *([last] if last > MAX_JOINS else [])]:
        a_k = np.zeros(n) if k == last else _right_acceleration(rest, k)  # the end: at rest, into the hold
        inp.target_position, inp.target_velocity = rest.q[k].tolist(), rest.dq[k].tolist()
        inp.target_acceleration = a_k.tolist()
        traj = Trajectory(n)
        if otg.calculate(inp, traj) not in (Result.Working, Result.Finished):
            continue  # e.g. the waypoint's acceleration cannot be held at its velocity within these limits
        overshoot = _overshoot(traj, point.q, rest.q[k])
        if best is None or overshoot < best[0]:
            best = (overshoot, k, traj)
        if overshoot <= OVERSHOOT_SLACK:
            break
    if best is None:
        raise TrajectoryError("ruckig found no way onto any waypoint of the path within the limits")
    _, k, traj = best
    if collides is not None:
        ts = np.arange(0.0, traj.duration, JOIN_STEP)
        hit = collides(np.array([traj.at_time(float(s))[0] for s in ts]), ts, min(k, len(path) - 1))
        if hit:
            raise JoinCollides(f"the join onto waypoint {k} of the path collides: {hit}")
    t, q, dq = _hermite_knots(traj, point, rest.q[k], rest.dq[k])
    return JointTrajectory(
        np.concatenate([t, t[-1] + rest.t[k + 1 :] - rest.t[k]]),
        np.concatenate([q, rest.q[k + 1 :]]),
        np.concatenate([dq, rest.dq[k + 1 :]]),
    )


def _right_acceleration(traj: JointTrajectory, k: int) -> np.ndarray:
    """The acceleration just after waypoint ``k`` (the segment starting there)."""
    seg = JointTrajectory(traj.t[k : k + 2] - traj.t[k], traj.q[k : k + 2], traj.dq[k : k + 2])
    return seg.acceleration(0.0)


def _overshoot(traj: Trajectory, q0: np.ndarray, q1: np.ndarray) -> float:
    """How far (rad, worst joint) ruckig's curve leaves the box between its start and its target."""
    ext = traj.position_extrema
    lo, hi = np.array([e.min for e in ext]), np.array([e.max for e in ext])
    return float(max(np.max(np.minimum(q0, q1) - lo), np.max(hi - np.maximum(q0, q1)), 0.0))


def _hermite_knots(traj: Trajectory, point: SplicePoint, q_end, dq_end):
    """Ruckig's curve as Hermite waypoints at every joint's phase boundaries: exact (each piece is a cubic). The
    ends are set to the splice point and the join waypoint exactly (ruckig reaches them to rounding)."""
    knots = [0.0, traj.duration]
    for prof in traj.profiles[0]:
        phases = [*prof.brake.t, *prof.t] if prof.brake.duration > 0 else list(prof.t)
        knots.extend(np.cumsum(phases))
    knots = np.unique(np.clip(knots, 0.0, traj.duration))
    keep = [0.0]
    for s in knots[1:]:
        if s - keep[-1] >= KNOT_MERGE:
            keep.append(float(s))
    keep[-1] = traj.duration
    t = np.array(keep)
    if len(t) < 2:
        t = np.array([0.0, max(traj.duration, KNOT_MERGE)])
    states = [traj.at_time(s) for s in t]
    q = np.array([s[0] for s in states])
    dq = np.array([s[1] for s in states])
    q[0], dq[0], q[-1], dq[-1] = point.q, point.dq, q_end, dq_end
    return t, q, dq

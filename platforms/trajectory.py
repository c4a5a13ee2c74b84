"""Time-parameterised joint trajectories and the limit checks every driver applies before moving.

Checks refuse, never clamp: a trajectory that would exceed a limit is a planning bug, and silently slowing it down
would hide the bug and change where the robot goes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qdgrasp.errors import QDGraspError


class TrajectoryError(QDGraspError, ValueError):
    """A trajectory is malformed or violates the platform's limits; the message names the joint and the time."""


@dataclass(frozen=True)
class JointTrajectory:
    """Arm joint positions ``q`` (N,n) at strictly increasing times ``t`` (N,) in seconds from the start.

    ``dq`` (N,n) are optional waypoint velocities; without them the trajectory is sampled piecewise-linearly.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None = None

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        q = np.atleast_2d(np.asarray(self.q, dtype=float))
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        if t.ndim != 1 or q.shape[0] != t.shape[0] or t.shape[0] < 2:
            raise TrajectoryError(
                f"expected t of shape (N,) and q of shape (N, n) with N >= 2; found {t.shape}, {q.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise TrajectoryError("trajectory contains NaN or inf")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise TrajectoryError("times must start at 0 and increase strictly")
        if self.dq is not None:
            dq = np.asarray(self.dq, dtype=float)
            if dq.shape != q.shape or not np.all(np.isfinite(dq)):
                raise TrajectoryError(f"dq must be finite with the shape of q {q.shape}; found {dq.shape}")
            object.__setattr__(self, "dq", dq)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def n(self) -> int:
        return self.q.shape[1]

    def sample(self, time: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at ``time`` (clamped to [0, duration]); cubic Hermite when ``dq`` is given."""
        s = float(np.clip(time, 0.0, self.duration))
        i = int(np.clip(np.searchsorted(self.t, s, side="right") - 1, 0, len(self.t) - 2))
        h = self.t[i + 1] - self.t[i]
        u = (s - self.t[i]) / h
        q0, q1 = self.q[i], self.q[i + 1]
        if self.dq is None:
            return q0 + u * (q1 - q0), (q1 - q0) / h
        m0, m1 = self.dq[i] * h, self.dq[i + 1] * h
        u2, u3 = u * u, u * u * u
        q = (2 * u3 - 3 * u2 + 1) * q0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * q1 + (u3 - u2) * m1
        dq = ((6 * u2 - 6 * u) * q0 + (3 * u2 - 4 * u + 1) * m0 + (-6 * u2 + 6 * u) * q1 + (3 * u2 - 2 * u) * m1) / h
        return q, dq

    def acceleration(self, time: float) -> np.ndarray | None:
        """The curve's acceleration at ``time`` (clamped to (0, duration]), from the segment that ends there at a
        waypoint (what the arm had just before it); None for piecewise-linear trajectories (no acceleration inside a
        segment, an impulse at the waypoints)."""
        if self.dq is None:
            return None
        s = float(np.clip(time, 0.0, self.duration))
        i = int(np.clip(np.searchsorted(self.t, s, side="left") - 1, 0, len(self.t) - 2))
        h = self.t[i + 1] - self.t[i]
        u = (s - self.t[i]) / h
        q0, q1, m0, m1 = self.q[i], self.q[i + 1], self.dq[i] * h, self.dq[i + 1] * h
        a3, b2 = 2 * (q0 - q1) + m0 + m1, 3 * (q1 - q0) - 2 * m0 - m1
        return (6 * a3 * u + 2 * b2) / h**2

    def stretched(self, f: float) -> JointTrajectory:
        """The same path run ``f`` times slower (``f`` < 1: faster): velocities / f, accelerations / f^2."""
        return JointTrajectory(self.t * f, self.q, None if self.dq is None else self.dq / f)

    def dense(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples every ``dt`` (and the end): times, positions, velocities."""
        times = np.append(np.arange(0.0, self.duration, dt), self.duration)
        qs, dqs = zip(*(self.sample(s) for s in times), strict=True)
        return times, np.array(qs), np.array(dqs)

    @staticmethod
    def through(path, limits, scale: float = 0.5, min_segment: float = 0.02) -> JointTrajectory:
        """A smooth trajectory through every row of ``path`` (no stop at the via-points: Catmull-Rom velocities made
        monotone as Fritsch-Carlson do, zero at both ends and where a joint turns, so no joint overshoots its
        waypoints: waypoints within the limits give a trajectory within them), timed by the slowest joint of each
        segment at ``scale`` of the velocity limits, then stretched until the exact bounds of ``check_trajectory``
        hold too. For dense waypoint paths (recorded grasps)."""
        q = np.atleast_2d(np.asarray(path, float))
        if len(q) == 1:
            q = np.vstack([q, q])
        vmax, amax = scale * np.asarray(limits.velocity), scale * np.asarray(limits.acceleration)
        seg = np.maximum(np.max(np.abs(np.diff(q, axis=0)) / vmax, axis=1), min_segment)
        for _ in range(8):
            t = np.concatenate([[0.0], np.cumsum(seg)])
            dq = np.zeros_like(q)
            secant = np.diff(q, axis=0) / np.diff(t)[:, None]
            left, right = secant[:-1], secant[1:]
            central = (q[2:] - q[:-2]) / (t[2:] - t[:-2])[:, None]
            monotone = (left * right) > 0
            bound = 3.0 * np.minimum(np.abs(left), np.abs(right))
            dq[1:-1] = np.where(monotone, np.sign(central) * np.minimum(np.abs(central), bound), 0.0)
            traj = JointTrajectory(t, q, dq)
            b = curve_bounds(traj)  # the exact bounds check_trajectory applies
            over = max(float(np.max(b.v / vmax)), float(np.sqrt(np.max(b.a / amax))))
            if over <= 1.0:
                return traj
            seg = seg * over * 1.02
        return traj

    @staticmethod
    def linear(q_start, q_goal, velocity_limits, acceleration_limits, scale: float = 0.5) -> JointTrajectory:
        """A rest-to-rest trapezoid-profile move, synchronised over joints, at ``scale`` of the limits."""
        q0, q1 = np.asarray(q_start, float), np.asarray(q_goal, float)
        d = np.abs(q1 - q0)
        vmax, amax = scale * np.asarray(velocity_limits), scale * np.asarray(acceleration_limits)
        # time of each joint's own trapezoid (or triangle), then stretch all to the slowest
        t_tri = 2 * np.sqrt(d / amax)
        t_trap = d / vmax + vmax / amax
        T = float(max(np.max(np.where(d <= vmax**2 / amax, t_tri, t_trap)), 1e-3))
        times = np.linspace(0.0, T, max(int(np.ceil(T / 0.01)) + 1, 3))
        s = times / T
        profile = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum-jerk shape: zero velocity and acceleration at the ends
        dprofile = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        q = q0 + profile[:, None] * (q1 - q0)
        dq = dprofile[:, None] * (q1 - q0)
        traj = JointTrajectory(times, q, dq)
        # the quintic peaks at 1.875 d/T in velocity and 5.77 d/T^2 in acceleration, its Hermite interpolation a
        # little more: stretched by the exact bounds
        return traj.within(vmax, amax)

    def within(self, velocity_limits, acceleration_limits, period: float = 0.004) -> JointTrajectory:
        """This trajectory slowed down uniformly just enough that the exact bounds of ``check_trajectory`` hold (the
        same path; unchanged if they already do). Velocities scale with 1/stretch, accelerations with 1/stretch^2
        (velocity jumps at kinks, seen over a period, with 1/stretch)."""
        traj = self
        for _ in range(4):
            b = curve_bounds(traj, period)
            over_v = float(np.max(b.v / np.asarray(velocity_limits)))
            over_a = float(np.max(b.a / np.asarray(acceleration_limits)))
            if over_v <= 1.0 and over_a <= 1.0:
                break
            traj = traj.stretched(max(over_v, np.sqrt(over_a), 1.0) * (1 + 1e-9))
        return traj


@dataclass(frozen=True)
class SplicePoint:
    """A running motion's commanded state at time ``t`` on the motion's clock (s from its start): where a
    continuation must start. ``ddq`` is the curve's acceleration there (None on piecewise-linear curves)."""

    t: float
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray | None = None


def spliced(traj: JointTrajectory, at: float, continuation: JointTrajectory) -> JointTrajectory:
    """``traj`` up to time ``at``, then ``continuation`` (its t = 0 at ``at``): the curve a driver streams after a
    splice. Exact: a Hermite segment cut at ``at`` is the Hermite segment of its values and derivatives there, so
    the first part is ``traj``'s own curve; the continuation's first waypoint is replaced by ``traj``'s state at
    ``at`` (the caller checks that they agree). Both must be Hermite (a polyline has a velocity jump at every
    waypoint: no single ``dq`` there)."""
    if traj.dq is None or continuation.dq is None:
        raise TrajectoryError("splicing needs Hermite trajectories (with dq), the running one and the continuation")
    if not 0.0 < at < traj.duration:
        raise TrajectoryError(f"splice time {at:.4f} s is outside the running trajectory (0, {traj.duration:.4f}) s")
    q, dq = traj.sample(at)
    keep = int(np.searchsorted(traj.t, at - 1e-9, side="left"))  # waypoints strictly before the cut (1e-9 apart)
    t = np.concatenate([traj.t[:keep], [at], at + continuation.t[1:]])
    return JointTrajectory(
        t,
        np.concatenate([traj.q[:keep], q[None], continuation.q[1:]]),
        np.concatenate([traj.dq[:keep], dq[None], continuation.dq[1:]]),
    )


def check_splice(combined: JointTrajectory, at: float, joint_names, limits, period: float = 0.004) -> None:
    """``check_trajectory`` on what a splice at ``at`` changes in the stream: ``combined`` (see ``spliced``) from
    2 (1 + JITTER) periods before ``at`` to its end and hold. Every command triple that can see the new part
    lies in that window (its span is at most 2 (1 + JITTER) periods); everything before was checked when the
    motion started. The window starts mid-stream (no hold before it) unless it reaches back to the start."""
    start = at - 2 * (1 + JITTER) * period
    i0 = max(int(np.searchsorted(combined.t, start, side="right")) - 1, 0)
    if i0 == 0:
        check_trajectory(combined, joint_names, limits, period=period)
        return
    c = combined
    window = JointTrajectory(c.t[i0:] - c.t[i0], c.q[i0:], None if c.dq is None else c.dq[i0:])
    check_trajectory(window, joint_names, limits, period=period, from_hold=False, t0=float(c.t[i0]))


#: the limit check assumes consecutive command times at least (1 - JITTER) and at most (1 + JITTER) periods apart
JITTER = 0.25
#: longest trajectory (waypoints) a driver checks; longer ones are refused before any work (bounded check time)
MAX_WAYPOINTS = 500_000
#: absolute slack on position limits (rad) and relative slack on velocity and acceleration limits (rounding only)
POSITION_TOLERANCE, RELATIVE_TOLERANCE = 1e-6, 1e-9


def streamed_from(traj: JointTrajectory, q_hold, limits, period: float = 0.004) -> JointTrajectory:
    """``traj`` as a driver streams it when the robot is being held at ``q_hold``: unchanged if it starts exactly
    there, else preceded by a rest-to-rest ramp from ``q_hold`` to its start (at 0.3 of the limits).

    A position step from the held command into the first sample would be an unbounded acceleration in the stream
    (the start tolerance, 0.02 rad within one 4 ms period, is 5 rad/s), and plans start from the measured state,
    which a position-controlled arm never matches exactly. The ramp is Hermite for Hermite trajectories; for
    piecewise-linear ones it is a ramp at 0.2 of the limits sampled every 3 periods (so one velocity step, at most
    0.2 x 3 periods x the acceleration limit, falls in each window of ``check_trajectory``: 0.8 of the limit).
    """
    q_hold = np.asarray(q_hold, float)
    if q_hold.shape != traj.q[0].shape:
        raise TrajectoryError(f"held position has shape {q_hold.shape}; the trajectory has {traj.n} joints")
    if np.array_equal(q_hold, traj.q[0]):
        return traj
    scale = 0.3 if traj.dq is not None else 0.2
    ramp = JointTrajectory.linear(q_hold, traj.q[0], limits.velocity, limits.acceleration, scale=scale)
    if traj.dq is None:  # the same minimum-jerk shape, slowed to a whole number of 3-period segments
        k = int(np.ceil(ramp.duration / (3 * period)))
        u = np.arange(k + 1) / k
        shape = 10 * u**3 - 15 * u**4 + 6 * u**5
        ramp = JointTrajectory(3 * period * k * u, q_hold + shape[:, None] * (traj.q[0] - q_hold))
    t = np.concatenate([ramp.t, ramp.duration + traj.t[1:]])
    q = np.concatenate([ramp.q[:-1], traj.q])
    dq = None if traj.dq is None else np.concatenate([ramp.dq[:-1], traj.dq])
    return JointTrajectory(t, q, dq)


def check_trajectory(
    traj: JointTrajectory,
    joint_names,
    limits,
    q_measured=None,
    start_tolerance: float = 0.02,
    period: float = 0.004,
    from_hold: bool = True,
    t0: float = 0.0,
) -> None:
    """Refuse ``traj`` unless every command a driver can stream from it, at any phase and with JITTER, stays within
    the position, velocity and acceleration limits; refuse it too if it starts away from ``q_measured``.

    What is streamed: samples of the trajectory's curve extended as a hold at ``q[0]`` before it (the driver holds
    there: see ``streamed_from``) and at ``q[-1]`` after it, at wall-clock ticks ``period`` apart; the velocity sent
    as feed-forward is the curve's own derivative (Hermite) or segment slope (linear), zero in the hold. The check
    is exact on that curve, not sampled:

    - position: the curve's extrema, per segment (waypoints, and the roots of a Hermite cubic's derivative);
    - velocity: the sup of |q'| (the slopes; a Hermite segment's quadratic at its ends and vertex). By the mean value
      theorem every finite difference (q(t2) - q(t1)) / (t2 - t1), for any sample times, is a value of q' between
      them, so this covers every phase and jitter, and the feed-forward velocities too;
    - acceleration: the second divided differences 2 q[t0, t1, t2] equal the integral of q'' against a hat function
      of unit area over [t0, t2], peak 2 / (t2 - t0). q'' is the Hermite segments' (linear: checked at their ends)
      plus velocity jumps at the kinks (linear waypoints, both ends of the curve into the holds), so the bound is
      sup |q''| + (the jumps within any window of 2 (1 + JITTER) periods) / ((1 - JITTER) period).

    The curve is the same whether ``dq`` is supplied or not: supplied velocities define the Hermite curve, so a
    lying ``dq`` shows up as the curve's own derivative, which is what is checked. Cost: O(N) vectorised.

    ``from_hold`` False: ``traj`` is the tail of a stream already under way (see ``check_splice``), so no hold
    precedes it; ``t0``: its start on the stream's clock, for the times in the messages.
    """
    names = list(joint_names)
    if traj.n != len(names):
        raise TrajectoryError(f"trajectory has {traj.n} joints; the arm has {len(names)} ({names})")
    if len(traj.t) > MAX_WAYPOINTS:
        raise TrajectoryError(f"trajectory has {len(traj.t)} waypoints; at most {MAX_WAYPOINTS} are checked")
    if not (np.isfinite(period) and period > 0):
        raise TrajectoryError(f"command period must be finite and positive; found {period}")
    if q_measured is not None:
        gap = np.abs(traj.q[0] - np.asarray(q_measured))
        j = int(np.argmax(gap))
        if gap[j] > start_tolerance:
            raise TrajectoryError(
                f"trajectory starts {gap[j]:.4f} rad from the measured position of joint '{names[j]}' "
                f"(tolerance {start_tolerance}); plan from the current state"
            )
    b = curve_bounds(traj, period, from_hold)
    if t0:
        b = CurveBounds(*(x + t0 if i % 2 else x for i, x in enumerate(vars(b).values())))
    check_within(b.q_min, b.t_min, limits.lower, names, "position", "below the lower limit", lower=True)
    check_within(b.q_max, b.t_max, limits.upper, names, "position", "above the upper limit")
    check_within(b.v, b.t_v, limits.velocity, names, "velocity", "above the velocity limit")
    check_within(b.a, b.t_a, limits.acceleration, names, "acceleration", "above the acceleration limit")


@dataclass(frozen=True)
class CurveBounds:
    """Per joint: exact extrema of the streamed curve and where (s from the trajectory's start) they occur."""

    q_min: np.ndarray
    t_min: np.ndarray
    q_max: np.ndarray
    t_max: np.ndarray
    v: np.ndarray
    t_v: np.ndarray
    a: np.ndarray
    t_a: np.ndarray


def curve_bounds(traj: JointTrajectory, period: float = 0.004, from_hold: bool = True) -> CurveBounds:
    """Exact sup-bounds of position, |velocity| and the acceleration seen at ``period`` (see ``check_trajectory``;
    ``from_hold`` False: no hold before the start, so no velocity jump into it).

    Works joint-major ((n, N) arrays) so that every reduction runs over contiguous memory."""
    t, q = traj.t, np.ascontiguousarray(traj.q.T)
    n, t0, t1 = traj.n, t[:-1], t[1:]
    h = t1 - t0
    q0, q1 = q[:, :-1], q[:, 1:]
    zero = np.zeros((n, 1))
    if traj.dq is None:
        # positions: the waypoints; velocity: the slopes; no acceleration inside a segment
        pos = [(q, t)]
        slope = (q1 - q0) / h
        vel = [(np.abs(slope), t0)]
        acc = [(np.zeros((n, 1)), t[:1])]
        kinks = np.abs(np.diff(np.hstack([zero, slope, zero]), axis=1)), t  # every waypoint; both ends into holds
    else:
        dq = np.ascontiguousarray(traj.dq.T)
        m0, m1 = dq[:, :-1] * h, dq[:, 1:] * h
        a3 = 2 * (q0 - q1) + m0 + m1  # p(u) = a3 u^3 + b2 u^2 + m0 u + q0 on u in [0, 1]
        b2 = 3 * (q1 - q0) - 2 * m0 - m1
        with np.errstate(divide="ignore", invalid="ignore"):
            # position: the ends and the roots of p'(u) = 3 a3 u^2 + 2 b2 u + m0 (stable quadratic formula)
            r = -(b2 + np.copysign(np.sqrt(np.maximum(b2 * b2 - 3 * a3 * m0, 0.0)), b2))
            u1 = np.where(a3 != 0, r / (3 * a3), -m0 / (2 * b2))
            u2 = m0 / r
            # velocity p'(u) / h: the waypoints' dq and the vertex of the quadratic
            uv = -b2 / (3 * a3)
        pos = [(q, t)]
        for u in (u1, u2):
            u = np.clip(np.where(np.isfinite(u), u, 0.0), 0.0, 1.0)  # 0: p(0), already a candidate
            pos.append((((a3 * u + b2) * u + m0) * u + q0, t0 + u * h))
        uv = np.clip(np.where(np.isfinite(uv), uv, 0.0), 0.0, 1.0)
        vel = [(np.abs(dq), t), (np.abs(((3 * a3 * uv + 2 * b2) * uv + m0) / h), t0 + uv * h)]
        # acceleration p''(u) / h^2 is linear in u: its ends
        acc = [(np.abs(2 * b2 / h**2), t0), (np.abs((6 * a3 + 2 * b2) / h**2), t1)]
        kinks = np.abs(dq[:, [0, -1]]), t[[0, -1]]  # from the hold into the start, from the end into the hold
    if not from_hold:  # the stream is under way at the start: its first jump is not one (nor its velocity's)
        jumps, at = kinks
        kinks = jumps[:, 1:], at[1:]
    q_min, t_min = _peak([(-x, s) for x, s in pos])
    q_max, t_max = _peak(pos)
    v, t_v = _peak(vel)
    a, t_a = _peak(acc)
    # velocity jumps within any window of 2 (1 + JITTER) periods (prefix sums over the kink times, shared by joints)
    jumps, at = kinks
    csum = np.hstack([zero, np.cumsum(jumps, axis=1)])
    end = np.searchsorted(at, at + 2 * (1 + JITTER) * period, side="left")
    mass, t_k = _peak([((csum[:, end] - csum[:, : len(at)]) / ((1 - JITTER) * period), at)])
    return CurveBounds(-q_min, t_min, q_max, t_max, v, t_v, a + mass, np.where(mass >= a, t_k, t_a))


def _peak(candidates) -> tuple[np.ndarray, np.ndarray]:
    """Per joint (row), the largest value over ``candidates`` [(values (n, K), times (K,) or (n, K))] and its time."""
    best, when = None, None
    for values, times in candidates:
        i = np.argmax(values, axis=1)
        rows = np.arange(values.shape[0])
        value, at = values[rows, i], np.broadcast_to(times, values.shape)[rows, i]
        if best is None:
            best, when = value, at
        else:
            better = value > best
            best, when = np.where(better, value, best), np.where(better, at, when)
    return best, when


def check_within(values, times, limit, names, what: str, how: str, lower: bool = False) -> None:
    """Refuse the first joint whose ``values`` (n,) pass ``limit`` (n,): above it, or below it if ``lower``.

    The one comparison both ends of a link use: drivers on their trajectories' bounds, the robot-side simulators on
    each command they receive. Positions get POSITION_TOLERANCE, rates RELATIVE_TOLERANCE (rounding, not margin);
    NaN never passes.
    """
    values, limit = np.asarray(values, float), np.broadcast_to(np.asarray(limit, float), np.shape(values))
    if what == "position":
        ok = values >= limit - POSITION_TOLERANCE if lower else values <= limit + POSITION_TOLERANCE
    else:
        ok = values <= limit * (1 + RELATIVE_TOLERANCE)
    bad = np.flatnonzero(~ok)
    if bad.size:
        j = int(bad[0])
        where = "" if times is None else f" at t={float(np.broadcast_to(times, values.shape)[j]):.4f} s"
        raise TrajectoryError(f"refused: {what} of joint '{names[j]}' is {values[j]:.4f}{where}, {how} {limit[j]:.4f}")


def check_command(q, dq, joint_names, limits, q_prev=None, elapsed: float = 0.0, slack: float = 0.0) -> None:
    """Refuse one received arm command (the robot side's check): a NaN or inf, a position outside the limits, a
    feed-forward velocity above the limit, or a step from ``q_prev`` (the last accepted command, ``elapsed`` s
    earlier) faster than the velocity limit over ``elapsed + slack`` (slack: the delivery jitter tolerated)."""
    names = list(joint_names)
    q, dq = np.asarray(q, float), np.asarray(dq, float)
    if q.shape != (len(names),) or dq.shape != q.shape:
        raise TrajectoryError(f"refused: command has shapes {q.shape}, {dq.shape}; the arm has {len(names)} joints")
    bad = np.flatnonzero(~(np.isfinite(q) & np.isfinite(dq)))
    if bad.size:
        j = int(bad[0])
        raise TrajectoryError(f"refused: command for joint '{names[j]}' is not finite (q {q[j]}, dq {dq[j]})")
    check_within(q, None, limits.lower, names, "position", "below the lower limit", lower=True)
    check_within(q, None, limits.upper, names, "position", "above the upper limit")
    check_within(np.abs(dq), None, limits.velocity, names, "feed-forward velocity", "above the velocity limit")
    if q_prev is not None:
        step = np.abs(q - np.asarray(q_prev, float)) / max(elapsed + slack, 1e-9)
        check_within(step, None, limits.velocity, names, "velocity of the command step", "above the velocity limit")

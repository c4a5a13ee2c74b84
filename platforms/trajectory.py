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
        segment at ``scale`` of the velocity limits, then stretched until the acceleration limits hold too. For dense
        waypoint paths (recorded grasps)."""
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
            _, _, v = traj.dense(0.004)
            a = np.abs(np.gradient(v, axis=0)) / 0.004
            over = max(float(np.max(np.abs(v) / vmax)), float(np.sqrt(np.max(a / amax))))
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
        # the quintic peaks at 1.875 d/T in velocity and 5.77 d/T^2 in acceleration: stretch until within limits
        peak_v = 1.875 * d / T
        peak_a = 5.7735 * d / T**2
        stretch = max(1.0, float(np.max(peak_v / vmax)), float(np.sqrt(np.max(peak_a / amax))))
        if stretch > 1.0 + 1e-9:
            return JointTrajectory(times * stretch, q, dq / stretch)
        return traj


def check_trajectory(
    traj: JointTrajectory,
    joint_names,
    limits,
    q_measured=None,
    start_tolerance: float = 0.02,
    tolerance: float = 1e-6,
    dt: float = 0.004,
) -> None:
    """Refuse ``traj`` if it leaves the position, velocity or acceleration limits, or starts away from ``q_measured``.

    Velocity and acceleration are checked on a dense resampling (every ``dt``), so a violation between waypoints
    cannot slip through.
    """
    if traj.n != len(joint_names):
        raise TrajectoryError(f"trajectory has {traj.n} joints; the arm has {len(joint_names)} ({list(joint_names)})")
    if q_measured is not None:
        gap = np.abs(traj.q[0] - np.asarray(q_measured))
        j = int(np.argmax(gap))
        if gap[j] > start_tolerance:
            raise TrajectoryError(
                f"trajectory starts {gap[j]:.4f} rad from the measured position of joint '{joint_names[j]}' "
                f"(tolerance {start_tolerance}); plan from the current state"
            )
    times, q, dq = traj.dense(dt)
    _refuse(q < limits.lower - tolerance, q, limits.lower, times, joint_names, "position", "below the lower limit")
    _refuse(q > limits.upper + tolerance, q, limits.upper, times, joint_names, "position", "above the upper limit")
    _refuse(
        np.abs(dq) > limits.velocity * (1 + 1e-6) + tolerance,
        np.abs(dq),
        limits.velocity,
        times,
        joint_names,
        "velocity",
        "above the velocity limit",
    )
    ddq = np.gradient(dq, times, axis=0)
    _refuse(
        np.abs(ddq) > limits.acceleration * (1 + 1e-2) + tolerance,
        np.abs(ddq),
        limits.acceleration,
        times,
        joint_names,
        "acceleration",
        "above the acceleration limit",
    )


def _refuse(bad, values, limit, times, names, what, how) -> None:
    if not np.any(bad):
        return
    k, j = np.argwhere(bad)[0]
    raise TrajectoryError(
        f"refused: {what} of joint '{names[j]}' is {values[k, j]:.4f} at t={times[k]:.3f} s, {how} "
        f"{float(np.broadcast_to(limit, values.shape[1:])[j]):.4f}"
    )

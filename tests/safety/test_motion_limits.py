"""Issue 12, item 1: no trajectory a driver accepts can make the commands it streams exceed a limit, and the
robot-side simulator refuses commands that do (NaN/inf, steps faster than the velocity limit).

The property test streams every accepted trajectory as ``TransportDriver`` does (``traj.sample(now - t0)`` at
wall-clock ticks: random phase, jitter, the hold before and after) and checks the finite differences with its own
straightforward computation, not with the checker's bounds.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from qdgrasp.errors import DriverError
from qdgrasp.platforms.trajectory import (
    JITTER,
    MAX_WAYPOINTS,
    JointTrajectory,
    TrajectoryError,
    check_command,
    check_trajectory,
    streamed_from,
)
from qdgrasp.sim.process import SimServerProcess, private_endpoints

from robot_side import robot_side_stalled


def _period(platform) -> float:
    return 1.0 / platform.config.driver.command_rate


def _refused(platform, traj, match, q_measured=None):
    with pytest.raises(TrajectoryError, match=match) as info:
        check_trajectory(traj, platform.arm_joints, platform.limits, q_measured, period=_period(platform))
    return str(info.value)


# -- the reproductions ----------------------------------------------------------------------------------------------
def test_a_step_between_two_close_waypoints_is_refused(platform):
    """Accepted by the sampled check (its 4 ms grid steps over the 0.1 ms segment): 15.7 rad/s streamed."""
    q0, e = platform.home, np.eye(platform.n_arm)[0]
    traj = JointTrajectory([0, 0.0039, 0.004, 1], [q0, q0, q0 + e, q0 + e])
    _refused(platform, traj, rf"velocity of joint '{platform.arm_joints[0]}' is \d+\.\d+ at t=0\.0039 s", q0)


def test_lying_derivatives_are_refused(platform):
    """dq = 0 at both ends of a 1 ms, 1 rad segment: the sampled check trusted them; the curve itself is 1500 rad/s."""
    q0, e = platform.home, np.eye(platform.n_arm)[0]
    traj = JointTrajectory([0, 0.001], [q0, q0 + e], dq=np.zeros((2, platform.n_arm)))
    _refused(platform, traj, rf"velocity of joint '{platform.arm_joints[0]}' is 1500\.0000 at t=0\.0005 s", q0)


@pytest.mark.parametrize("linear", [False, True])
def test_starting_at_full_speed_is_refused(platform, linear):
    """A stream goes from the hold to full speed in one command period: unbounded acceleration."""
    q0, j = platform.home, 1
    v = np.zeros(platform.n_arm)
    v[j] = 0.9 * platform.limits.velocity[j]
    T = 0.1 / v[j]
    dq = None if linear else np.stack([v, v])
    traj = JointTrajectory([0, T], [q0, q0 + v * T], dq)
    _refused(platform, traj, rf"acceleration of joint '{platform.arm_joints[j]}' is \d+\.\d+ at t=0\.0000 s")


def test_ending_at_full_speed_is_refused(platform):
    """The first half of a rest-to-rest move ends at its peak speed, and the stream then holds: a stop in one period."""
    q0, j, lim = platform.home, 1, platform.limits
    rest = JointTrajectory.linear(q0, q0 + 0.1 * np.eye(platform.n_arm)[j], lim.velocity, lim.acceleration, 1.0)
    half = len(rest.t) // 2
    cut = JointTrajectory(rest.t[: half + 1], rest.q[: half + 1], rest.dq[: half + 1])
    t_end = f"{cut.duration:.4f}".replace(".", r"\.")
    _refused(platform, cut, rf"acceleration of joint '{platform.arm_joints[j]}' is \d+\.\d+ at t={t_end} s")


def test_the_driver_refuses_them_and_nothing_moves(platform):
    """Through the in-process SimDriver (``Driver.execute`` is the one every driver inherits)."""
    from qdgrasp.sim.sim_driver import SimDriver

    with SimDriver(platform) as driver:
        q0, e = driver.read_state().q, np.eye(platform.n_arm)[0]
        for traj in (
            JointTrajectory([0, 0.0039, 0.004, 1], [q0, q0, q0 + e, q0 + e]),
            JointTrajectory([0, 0.001], [q0, q0 + e], dq=np.zeros((2, platform.n_arm))),
        ):
            with pytest.raises(TrajectoryError, match=platform.arm_joints[0]):
                driver.execute(traj)
            np.testing.assert_allclose(driver.read_state().q, q0, atol=1e-9)


def test_too_many_waypoints_are_refused_before_any_work(platform):
    n = MAX_WAYPOINTS + 1
    traj = JointTrajectory(np.arange(n) * 0.01, np.broadcast_to(platform.home, (n, platform.n_arm)))
    _refused(platform, traj, f"{n} waypoints; at most {MAX_WAYPOINTS}")


def test_the_planner_constructors_pass_at_their_limits(platform):
    """``linear`` and ``through`` at scale 1 are stretched to the exact bounds: accepted, and not slower than needed."""
    rng = np.random.default_rng(1)
    lim, P = platform.limits, _period(platform)
    for _ in range(10):
        a, b = rng.uniform(lim.lower, lim.upper), rng.uniform(lim.lower, lim.upper)
        path = np.clip(a + np.cumsum(rng.normal(0, 0.03, (50, platform.n_arm)), axis=0), lim.lower, lim.upper)
        for traj in (
            JointTrajectory.linear(a, b, lim.velocity, lim.acceleration, 1.0),
            JointTrajectory.through(path, lim),
        ):
            check_trajectory(traj, platform.arm_joints, lim, period=P)
    fast = JointTrajectory.linear(a, b, lim.velocity, lim.acceleration, 1.0)
    _refused(platform, JointTrajectory(fast.t * 0.98, fast.q, fast.dq / 0.98), "velocity|acceleration")


# -- property: what is streamed stays within the limits --------------------------------------------------------------
def _sample_all(traj: JointTrajectory, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``traj.sample`` at all ``times`` at once (the same formulas, spot-checked against it)."""
    s = np.clip(times, 0.0, traj.duration)
    i = np.clip(np.searchsorted(traj.t, s, side="right") - 1, 0, len(traj.t) - 2)
    h = (traj.t[i + 1] - traj.t[i])[:, None]
    u = ((s - traj.t[i]) / h[:, 0])[:, None]
    q0, q1 = traj.q[i], traj.q[i + 1]
    if traj.dq is None:
        q, dq = q0 + u * (q1 - q0), (q1 - q0) / h
    else:
        m0, m1 = traj.dq[i] * h, traj.dq[i + 1] * h
        q = (
            (2 * u**3 - 3 * u**2 + 1) * q0
            + (u**3 - 2 * u**2 + u) * m0
            + (-2 * u**3 + 3 * u**2) * q1
            + (u**3 - u**2) * m1
        )
        dq = (
            (6 * u**2 - 6 * u) * q0 + (3 * u**2 - 4 * u + 1) * m0 + (6 * u - 6 * u**2) * q1 + (3 * u**2 - 2 * u) * m1
        ) / h
    for k in np.linspace(0, len(times) - 1, 3).astype(int):
        np.testing.assert_allclose(np.vstack(traj.sample(times[k])), np.vstack([q[k], dq[k]]), rtol=1e-9, atol=1e-9)
    return q, dq


def _stream(traj: JointTrajectory, q_hold, period: float, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Commands as TransportDriver sends them: holds, then ``traj.sample(tick - t0)`` at ticks ``period`` apart with
    random phase and lateness up to JITTER periods, zero velocity from the end on, then holds at the end."""
    phase = rng.uniform(0, period)
    k = np.arange(-3, int(np.ceil(traj.duration / period)) + 4)
    times = phase + k * period + rng.uniform(0, JITTER * period, len(k)) * rng.integers(0, 2)
    q, dq = _sample_all(traj, times)
    before, after = times < 0, times >= traj.duration
    q[before] = q_hold
    dq[before | after] = 0.0
    return times, q, dq


def _stream_violation(platform, times, q, dq) -> str | None:
    """Finite differences over the actual spacing: velocity dq/dt, acceleration the second divided difference."""
    lim = platform.limits
    v = np.diff(q, axis=0) / np.diff(times)[:, None]
    a = np.diff(v, axis=0) / ((times[2:] - times[:-2]) / 2)[:, None]
    checks = [
        ("below lower", lim.lower - q - 1e-6),
        ("above upper", q - lim.upper - 1e-6),
        ("feed-forward", np.abs(dq) - lim.velocity * (1 + 1e-9) - 1e-9),
        ("velocity", np.abs(v) - lim.velocity * (1 + 1e-9) - 1e-7),
        ("acceleration", np.abs(a) - lim.acceleration * (1 + 1e-9) - 1e-5),
    ]
    for what, excess in checks:
        if np.any(excess > 0):
            k, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
            return f"{what} of joint {j} at t={times[k]:.4f} exceeds by {excess[k, j]:.3g}"
    return None


def _adversarial(platform, rng) -> tuple[JointTrajectory, np.ndarray]:
    """One trajectory and the held command the driver would ramp from: tiny segments, steps, lying derivatives,
    start and end speeds, dense polylines, and smooth moves scaled to straddle the exact limits."""
    lim, n, P = platform.limits, platform.n_arm, _period(platform)
    lo, hi = lim.lower + 0.05, lim.upper - 0.05
    q0 = rng.uniform(lo, hi)
    kind = rng.integers(0, 7)
    if kind == 0:  # random polyline: tiny segments and steps
        m = rng.integers(2, 12)
        t = np.concatenate([[0.0], np.cumsum(10.0 ** rng.uniform(-5, -0.5, m - 1))])
        q = np.clip(q0 + np.cumsum(rng.normal(0, 10.0 ** rng.uniform(-5, -1), (m, n)), axis=0), lo, hi)
        traj = JointTrajectory(t, q)
    elif kind == 1:  # random Hermite with lying derivatives
        m = rng.integers(2, 10)
        t = np.concatenate([[0.0], np.cumsum(10.0 ** rng.uniform(-4, 0, m - 1))])
        q = np.clip(q0 + np.cumsum(rng.normal(0, 10.0 ** rng.uniform(-5, -1), (m, n)), axis=0), lo, hi)
        dq = rng.normal(0, 1, (m, n)) * lim.velocity * 10.0 ** rng.uniform(-3, 0)
        dq[[0, -1]] *= rng.integers(0, 2, (2, 1))  # sometimes at rest at the ends
        traj = JointTrajectory(t, q, dq)
    else:
        q1 = np.clip(q0 + rng.normal(0, 0.3, n), lo, hi)
        if kind == 2:  # rest-to-rest, then cut to start and/or end at speed
            base = JointTrajectory.linear(q0, q1, lim.velocity, lim.acceleration, 1.0)
            i, j = sorted(rng.integers(0, len(base.t), 2))
            i, j = (0, len(base.t) - 1) if j - i < 1 else (i, j)
            traj = JointTrajectory(base.t[i : j + 1] - base.t[i], base.q[i : j + 1], base.dq[i : j + 1])
        else:
            path = np.clip(q0 + np.cumsum(rng.normal(0, 0.05, (rng.integers(2, 30), n)), axis=0), lo, hi)
            base = (
                JointTrajectory.through(path, lim, scale=1.0)
                if kind < 5
                else JointTrajectory.linear(q0, q1, lim.velocity, lim.acceleration, 1.0)
            )
            stretch = rng.uniform(0.97, 1.05)  # around the exact limits: about half accepted
            if kind in (3, 5):
                traj = JointTrajectory(base.t * stretch, base.q, base.dq / stretch)
            else:  # the same curve as a polyline sampled every 0.3 to 5 periods: kinks at the command period
                s = rng.uniform(0.3, 5) * P * stretch
                t = np.append(np.arange(0.0, base.duration, s), base.duration)
                traj = JointTrajectory(t * stretch, _sample_all(base, t)[0])
    held = traj.q[0] + (rng.uniform(-0.02, 0.02, n) * rng.integers(0, 2) if rng.random() < 0.5 else 0.0)
    return traj, np.clip(held, lim.lower, lim.upper)


def test_no_accepted_trajectory_streams_commands_beyond_a_limit(platform):
    """Thousands of adversarial trajectories; every accepted one is streamed and its finite differences checked."""
    rng = np.random.default_rng(12)
    P, names, lim = _period(platform), platform.arm_joints, platform.limits
    accepted = refused = 0
    deadline = time.monotonic() + 60  # bounded even on a starved machine
    for trial in range(2000):
        if time.monotonic() > deadline:
            break
        traj, held = _adversarial(platform, rng)
        try:  # what Driver.execute does
            check_trajectory(traj, names, lim, traj.q[0], period=P)
            streamed = streamed_from(traj, held, lim, P)
            check_trajectory(streamed, names, lim, period=P)
        except TrajectoryError:
            refused += 1
            continue
        accepted += 1
        violation = _stream_violation(platform, *_stream(streamed, held, P, rng))
        assert violation is None, f"trial {trial}: accepted, but streamed {violation}"
    print(f"{platform.name}: {accepted} accepted, {refused} refused")
    assert accepted >= 200 and refused >= 200, (accepted, refused)


def test_a_held_command_away_from_the_start_is_ramped_within_the_limits(platform):
    """Plans start from the measured state; the robot is held at the last command: a step between them in one
    period would be 5 rad/s for the 0.02 rad start tolerance. The driver ramps instead."""
    lim, P = platform.limits, _period(platform)
    q0 = platform.home
    traj = JointTrajectory.linear(q0, q0 + 0.2, lim.velocity, lim.acceleration, 0.5)
    held = q0 + 0.02 * np.sign(np.arange(platform.n_arm) % 2 - 0.5)
    step = JointTrajectory(np.r_[0.0, P, P + traj.t[1:]], np.vstack([held, traj.q]), np.vstack([0 * held, traj.dq]))
    _refused(platform, step, "velocity|acceleration")  # what streaming without a ramp would send
    for t in (traj, JointTrajectory([0.0, 20.0], [q0, q0 + 0.05])):
        ramped = streamed_from(t, held, lim, P)
        assert ramped.duration > t.duration and np.array_equal(ramped.q[0], held)
        assert np.array_equal(ramped.q[-1], t.q[-1])
        check_trajectory(ramped, platform.arm_joints, lim, period=P)


# -- the robot side ---------------------------------------------------------------------------------------------------
def test_check_command_refuses_non_finite_and_fast_steps(platform):
    lim, names, q = platform.limits, platform.arm_joints, platform.home
    zero = np.zeros(platform.n_arm)
    check_command(q, zero, names, lim, q - 0.001, elapsed=0.004)
    for dq, match in ((np.r_[np.nan, zero[1:]], "not finite"), (np.r_[np.inf, zero[1:]], "not finite")):
        with pytest.raises(TrajectoryError, match=f"joint '{names[0]}' is {match}"):
            check_command(q, dq, names, lim)
    fast = q + np.r_[0.0, 1.0, zero[2:]]
    with pytest.raises(TrajectoryError, match=f"velocity of the command step of joint '{names[1]}'"):
        check_command(fast, zero, names, lim, q, elapsed=0.004, slack=0.1)


def _send_raw_commands(platform, q, dq, seconds: float = 0.1) -> None:
    """Publish arm commands on the platform's command channel directly (a buggy or hostile sender)."""
    from qdgrasp.platforms.transports.links import DrakePandaClient, JointLcmClient

    arm = platform.config.driver.transports["arm"]
    client = (DrakePandaClient if arm.protocol == "drake_panda" else JointLcmClient)(arm, platform.n_arm)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            client.send(q, dq)
            time.sleep(0.002)
    finally:
        client.close()


@pytest.mark.parametrize("bad", ["nan_velocity", "inf_velocity", "fast_step"])
def test_sim_server_refuses_bad_commands_holds_and_the_driver_sees_the_fault(platform, bad):
    """Before: one NaN-velocity command corrupted the simulated arm for good. Now the server holds and reports a
    fault; the real driver (in this process) fails its motion and refuses to read a faulty state."""
    endpoints = private_endpoints(platform)
    if endpoints.config.driver.transports["arm"].kind != "lcm":
        pytest.skip("arm transport is not LCM")
    server = SimServerProcess(endpoints).start()
    try:
        with endpoints.driver_class()(endpoints) as driver:
            for attempt in range(3):
                q = driver.read_state().q
                traj = JointTrajectory.linear(q, q + 0.3, platform.limits.velocity, platform.limits.acceleration, 0.1)
                motion = driver.execute(traj, blocking=False)
                time.sleep(0.2)
                if not motion.done or attempt == 2 or not robot_side_stalled(motion.error):
                    break
                time.sleep(0.5)  # the simulated robot, another process on this machine, stalled: not what is tested
            dq = np.zeros(platform.n_arm)
            target = driver.read_state().q.copy()
            if bad == "fast_step":
                target[1] += -0.6 if target[1] > 0 else 0.6  # 0.6 rad in one command: beyond v_max * (dt + slack)
            else:
                dq[0] = np.nan if bad == "nan_velocity" else np.inf
            assert traj.duration > 1.5 and not motion.done, motion.error  # the fault comes mid-motion
            _send_raw_commands(endpoints, target, dq)
            with pytest.raises(DriverError, match=r"fault|mode"):
                motion.wait(timeout=traj.duration + 5.0)
            with pytest.raises(DriverError, match=r"fault|mode"):
                driver.read_state()
            time.sleep(0.3)
            q_fault = np.array(driver.arm.latest.q)
            time.sleep(0.3)
            held = np.array(driver.arm.latest.q)
            assert np.all(np.isfinite(held))
            np.testing.assert_allclose(held, q_fault, atol=1e-3)  # the arm holds, though the driver still streams
            assert np.abs(held - target).max() > 0.05 or bad != "fast_step"  # it did not jump to the bad target
        out = server.stop()
        assert '"command_faults": 1' in out
    finally:
        server.kill()


def test_sim_server_accepts_a_checked_motion_without_fault(platform):
    """The robot-side check does not trip on what the driver streams (held command ramped, trajectory checked)."""
    endpoints = private_endpoints(platform)
    server = SimServerProcess(endpoints).start()
    try:
        with endpoints.driver_class()(endpoints) as driver:
            for offset in (0.2, -0.2):
                q = driver.read_state().q  # measured, not the held command: the driver ramps between them
                lim = platform.limits
                motion = driver.execute(JointTrajectory.linear(q, q + offset, lim.velocity, lim.acceleration, 1.0))
                assert motion.error is None and driver.read_state().healthy
        out = server.stop()
        assert "command_faults" not in out
    finally:
        server.kill()

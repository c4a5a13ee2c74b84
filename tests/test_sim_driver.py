"""The simulation driver and the base class's safety checks: refuse, never clamp, and never move when refusing."""

from __future__ import annotations

import time

import numpy as np
import pytest

from qdgrasp.errors import DriverError, NotFoundError
from qdgrasp.platforms.trajectory import JointTrajectory, TrajectoryError
from qdgrasp.sim.sim_driver import SimDriver


@pytest.fixture
def driver(platform):
    with SimDriver(platform) as d:
        yield d


def _linear(p, q0, q1, scale=0.5):
    return JointTrajectory.linear(q0, q1, p.limits.velocity, p.limits.acceleration, scale=scale)


def test_executes_within_tolerance_and_reports_progress(platform, driver):
    q0 = driver.read_state().q
    traj = _linear(platform, q0, platform.home + 0.25)
    motion = driver.execute(traj)
    assert motion.progress == 1.0 and motion.error is None
    np.testing.assert_allclose(driver.read_state().q, traj.q[-1], atol=1e-3)
    np.testing.assert_allclose(driver.world.tcp_pose(), platform.kinematics().fk(traj.q[-1]), atol=2e-3)


def test_every_synergy_reaches_its_closing_target_in_free_air(platform, driver):
    g = platform.gripper
    for synergy in g.synergy_names:
        for closing in (0.0, 1.0):
            driver.command_gripper(synergy, closing, duration=1.5)
            want = g.posture(synergy, closing)
            got = driver.read_state().gripper
            for j in g.actuated:
                assert got[j] == pytest.approx(want[j], abs=0.03), (synergy, closing, j)


def test_async_motion_can_be_cancelled(platform):
    with SimDriver(platform, realtime=True) as driver:
        motion = driver.execute(_linear(platform, platform.home, platform.home + 0.5, scale=0.2), blocking=False)
        time.sleep(0.2)
        assert not motion.done and 0 < motion.progress < 1
        with pytest.raises(DriverError, match="already running"):
            driver.execute(_linear(platform, platform.home, platform.home + 0.1))
        motion.cancel()
        assert motion.cancelled
        q = driver.read_state().q
        assert np.abs(q - platform.home).max() > 1e-3  # it had moved, and it stopped short of the goal
        assert np.abs(q - (platform.home + 0.5)).max() > 0.05


def _assert_refused(driver, traj, match):
    q_before = driver.read_state().q
    with pytest.raises(TrajectoryError, match=match):
        driver.execute(traj)
    np.testing.assert_allclose(driver.read_state().q, q_before, atol=1e-9)  # nothing moved


def test_position_limit_is_refused(platform, driver):
    goal = platform.home.copy()
    goal[0] = platform.limits.upper[0] + 0.05
    traj = JointTrajectory([0.0, 20.0], [platform.home, goal])
    _assert_refused(driver, traj, f"position of joint '{platform.arm_joints[0]}'.*above the upper limit")


def test_velocity_limit_is_refused(platform, driver):
    goal = platform.home.copy()
    goal[1] += 0.2
    vmax = platform.limits.velocity[1]
    duration = 0.2 / (0.8 * vmax) / 2  # twice too fast for a linear segment
    traj = JointTrajectory([0.0, duration], [platform.home, goal])
    _assert_refused(driver, traj, f"velocity of joint '{platform.arm_joints[1]}'")


def test_acceleration_limit_is_refused(platform, driver):
    fast = _linear(platform, platform.home, platform.home + 0.4, scale=1.0)
    too_fast = JointTrajectory(fast.t * 0.7, fast.q, fast.dq / 0.7)  # 2x the acceleration, 1.4x the velocity
    slow_v = platform.limits.velocity.copy() * 10  # the velocity check alone would pass
    p_fast = JointTrajectory.linear(
        platform.home, platform.home + 0.05, slow_v, platform.limits.acceleration * 4, scale=1.0
    )
    _assert_refused(driver, p_fast, "acceleration")
    _assert_refused(driver, too_fast, "velocity|acceleration")


def test_start_away_from_the_measured_state_is_refused(platform, driver):
    start = platform.home + 0.1
    _assert_refused(driver, _linear(platform, start, platform.home), "starts .* from the measured position")


def test_malformed_trajectories_are_rejected(platform):
    with pytest.raises(TrajectoryError, match="NaN"):
        JointTrajectory([0.0, 1.0], [platform.home, np.full(platform.n_arm, np.nan)])
    with pytest.raises(TrajectoryError, match="increase"):
        JointTrajectory([0.0, 1.0, 1.0], [platform.home] * 3)
    with pytest.raises(TrajectoryError, match="shape"):
        JointTrajectory([0.0], [platform.home])


def test_wrong_joint_count_and_unknown_synergy(platform, driver):
    traj = JointTrajectory([0.0, 1.0], np.zeros((2, platform.n_arm + 1)))
    with pytest.raises(TrajectoryError, match="joints"):
        driver.execute(traj)
    with pytest.raises(NotFoundError, match="unknown synergy"):
        driver.command_gripper("vulcan_salute")


def test_linear_profile_respects_the_limits(platform):
    from qdgrasp.platforms.trajectory import check_trajectory

    rng = np.random.default_rng(0)
    for _ in range(20):
        q0 = rng.uniform(platform.limits.lower, platform.limits.upper)
        q1 = rng.uniform(platform.limits.lower, platform.limits.upper)
        traj = _linear(platform, q0, q1, scale=1.0)
        check_trajectory(traj, platform.arm_joints, platform.limits, q0)  # must not raise
        q, dq = traj.sample(traj.duration)
        np.testing.assert_allclose(q, q1, atol=1e-12)
        np.testing.assert_allclose(dq, 0.0, atol=1e-9)

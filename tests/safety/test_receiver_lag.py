"""A receive thread kept from running is no silent robot: statuses queued behind it are not judged as lost, up to
``RECEIVER_LAG_LIMIT``; beyond it the process itself cannot see the robot, and the motion fails.

The receive thread is held for real: a slow handler on another channel of the driver's own LCM bus blocks it
while the simulated robot (another process) keeps publishing, as the GIL or the scheduler does on a busy machine.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import lcm
import numpy as np
import pytest

from qdgrasp.errors import DriverError
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.platforms.transport_driver import TransportDriver
from qdgrasp.platforms.transports.lcmtypes.qdgrasp_lcm import lcmt_joint_status
from qdgrasp.platforms.transports.links import COMMAND_TIMEOUT, RECEIVER_LAG_LIMIT, JointSample, Link
from qdgrasp.sim.process import SHARED_HOST_STATUS_TIMEOUT

from robot_side import robot_side_stalled

SLOW_CHANNEL = "qdgrasp_test_slow_handler"


def _hold_receiver(driver: TransportDriver, seconds: float) -> threading.Event:
    """Block the arm link's receive thread for ``seconds`` (its next message is a slow one); set when it ends."""
    released = threading.Event()

    def slow(_msg) -> None:
        time.sleep(seconds)
        released.set()

    driver.arm.bus.subscribe(SLOW_CHANNEL, lcmt_joint_status, slow)
    lcm.LCM(driver.arm.bus.url).publish(SLOW_CHANNEL, lcmt_joint_status().encode())
    return released


def _slow_move(platform, q_from, back: bool = False):
    """From ``q_from`` to home + 0.6 rad (``back``: to home) at a tenth of the limits."""
    goal = platform.home if back else platform.home + 0.6
    return JointTrajectory.linear(q_from, goal, platform.limits.velocity, platform.limits.acceleration, scale=0.1)


def test_silence_is_judged_when_the_receiver_had_caught_up():
    link = Link(3)
    link.latest = JointSample(None, None, stamp=10.0)
    link.caught_up = 10.05  # the receiver had handled everything at 10.05: the robot spoke at 10.0
    assert link.silence(10.5) == pytest.approx(0.05)
    link.caught_up = 10.5  # caught up now: silent since 10.0
    assert link.silence(10.5) == pytest.approx(0.5)
    link.caught_up = 9.0  # behind beyond the limit: judged on what it handled
    assert link.silence(9.0 + RECEIVER_LAG_LIMIT + 0.5) == pytest.approx(RECEIVER_LAG_LIMIT - 0.5)


def test_a_receive_backlog_shorter_than_the_limit_does_not_abort_the_motion(endpoints, server):
    with TransportDriver(endpoints) as driver:
        for attempt in range(3):  # the robot side, another process here, or this one may stall besides the backlog
            try:
                move = _slow_move(endpoints, driver.read_state().q, back=attempt % 2 == 1)
                motion = driver.execute(move, blocking=False)
                hold = 3 * driver.status_timeout
                assert motion.duration > 2 * hold
                released = _hold_receiver(driver, hold)
                assert released.wait(10.0)
                driver.read_state()  # right after the backlog: the robot spoke all along
                motion.wait(timeout=motion.duration + 10.0)  # raises if the motion was aborted
                return
            except DriverError as exc:
                if attempt == 2 or not robot_side_stalled(exc):
                    raise
                time.sleep(1.0)


def test_a_receiver_stuck_beyond_the_limit_fails_the_motion(endpoints, server):
    with TransportDriver(endpoints) as driver:
        motion = driver.execute(_slow_move(endpoints, driver.read_state().q), blocking=False)
        assert motion.duration > RECEIVER_LAG_LIMIT + 1.0
        _hold_receiver(driver, RECEIVER_LAG_LIMIT + 0.6)
        with pytest.raises(DriverError, match="status lost"):
            motion.wait(timeout=motion.duration + 10.0)
        assert 0.0 < motion.progress < 1.0


def test_the_robot_sides_watchdog_judges_command_silence_when_its_receiver_had_caught_up(endpoints):
    """Before: the simulated robot's watchdog aged the last command by the clock alone, so a robot side whose own
    receive thread lagged behind (a busy machine) stopped the arm, then refused the driver's next command as a jump
    from the stop: "robot reports a fault" under load without any fault."""
    from qdgrasp.sim.server import SimServer

    server = SimServer(endpoints)
    try:
        if not hasattr(server.arm, "bus"):
            pytest.skip(f"{endpoints.name}: the arm's robot side is not on LCM")
        hold = server.world.arm_state()[0]
        server.arm.latest = JointSample(hold, np.zeros_like(hold), stamp=time.monotonic())
        server._apply_commands(time.monotonic())
        assert server.moving
        blocked = 4 * server.watchdog
        released = threading.Event()

        def slow(_msg) -> None:
            time.sleep(blocked)
            released.set()

        server.arm.bus.subscribe(SLOW_CHANNEL, lcmt_joint_status, slow)
        lcm.LCM(server.arm.bus.url).publish(SLOW_CHANNEL, lcmt_joint_status().encode())
        time.sleep(2 * server.watchdog)  # the receive thread is held: commands may be queued behind it
        server._apply_commands(time.monotonic())
        assert server.moving and server.stats["watchdog_stops"] == 0, "a receive backlog stopped the arm"
        assert released.wait(10.0)
        deadline = time.monotonic() + 10.0
        while server.moving and time.monotonic() < deadline:  # caught up, and still no command: now it stops
            server._apply_commands(time.monotonic())
            time.sleep(0.01)
        assert not server.moving and server.stats["watchdog_stops"] == 1
    finally:
        server.close()


def test_a_command_stream_paused_beyond_the_robots_watchdog_resumes_where_it_paused(endpoints, server):
    """Before: after a pause of this process the driver went on with the trajectory's sample for *now*, a jump from
    where the robot's watchdog had stopped the arm: the robot side refused it and latched a fault until restart."""
    lim = endpoints.limits
    with TransportDriver(endpoints) as driver:
        q = driver.read_state().q
        goal = endpoints.home + 0.6  # as ``_slow_move``: free of the table on every platform
        for attempt in range(3):  # the simulated robot, another process here, may itself stall meanwhile
            start, to = driver.read_state().q, (goal, q)[attempt % 2]
            move = JointTrajectory.linear(start, to, lim.velocity, lim.acceleration, 0.5)
            pauses = driver.pauses
            motion = driver.execute(move, blocking=False)
            time.sleep(0.2)
            with driver._stream_lock:  # the streaming thread is held, as the scheduler holds a starved process
                time.sleep(3 * COMMAND_TIMEOUT)
            try:
                motion.wait(timeout=motion.duration + 10.0)
                break
            except DriverError as exc:
                if attempt == 2 or not robot_side_stalled(exc):
                    raise
                time.sleep(1.0)
        assert driver.pauses == pauses + 1
        np.testing.assert_allclose(driver.read_state().q, to, atol=0.2)  # it went on to the end, healthy


def test_a_blocking_wait_lasts_while_the_motion_progresses_and_fails_when_it_stands_still(monkeypatch):
    """Before: a blocking gripper command waited its duration + 5 s of wall time, and a simulated close on a busy
    machine (slower than the wall clock) failed ``driver_fault`` without a fault."""
    from qdgrasp.platforms import driver as driver_module
    from qdgrasp.platforms.driver import Driver, Motion

    monkeypatch.setattr(driver_module, "STALL_S", 0.5)
    slow = Motion(duration=0.1)

    def crawl() -> None:  # 2 s of wall time for a 0.1 s motion: beyond duration + STALL_S, but always progressing
        for k in range(1, 21):
            time.sleep(0.1)
            slow._set_progress(k / 20)
        slow._finish()

    threading.Thread(target=crawl, daemon=True).start()
    Driver._wait(slow, None)
    assert slow.done and slow.error is None

    stuck = Motion(duration=0.1)
    stuck._set_progress(0.4)
    t = time.monotonic()
    with pytest.raises(DriverError, match=r"no progress for 0\.5 s"):
        Driver._wait(stuck, None)
    assert time.monotonic() - t < 5.0


def test_a_robot_side_frozen_mid_motion_comes_back_without_a_jump(endpoints, server):
    """The sim-server stopped (SIGSTOP) for 0.3 s while the arm moves at full speed, as a busy host leaves it
    unscheduled, with the status timeout of a sim-server world: the motion goes on. Before: its physics caught up
    in bursts after the stop, and a status showed more motion than its clock allowed (``status jumped 0.108 rad on
    joint 1 in 7.0 ms ... a second publisher?``)."""
    platform = endpoints.with_endpoints(status_timeout=SHARED_HOST_STATUS_TIMEOUT)
    lim = platform.limits
    with TransportDriver(platform) as driver:
        q = driver.read_state().q
        goal = platform.home + 0.6  # as ``_slow_move``: free of the table on every platform
        for attempt in range(2):
            to = (goal, q)[attempt % 2]
            for start in range(3):  # its checks before the motion may see the robot side stall, as anywhere here
                move = JointTrajectory.linear(driver.read_state().q, to, lim.velocity, lim.acceleration, 1.0)
                try:
                    motion = driver.execute(move, blocking=False)
                    break
                except DriverError as exc:
                    if start == 2 or not robot_side_stalled(exc):
                        raise
                    time.sleep(0.5)
            time.sleep(move.duration / 3)
            os.kill(server.pid, signal.SIGSTOP)
            time.sleep(0.3)
            os.kill(server.pid, signal.SIGCONT)
            motion.wait(timeout=move.duration + 10.0)
            time.sleep(0.5)  # the arm, behind its command stream since the stop, catches up at its velocity limits
            # at the end, as the test above (the simulated UR5's shoulder sags 0.16 rad at that pose, stop or not)
            np.testing.assert_allclose(driver.read_state().q, to, atol=0.2)

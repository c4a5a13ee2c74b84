"""The real drivers against ``qdgrasp sim-server`` in another process, over the real transports, with faults."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from qdgrasp.errors import DriverError
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.platforms.transports.lcm_bus import LcmBus

from robot_side import robot_side_stalled


def move(platform, q_from, offset=0.3, scale=0.5):
    return JointTrajectory.linear(
        q_from, platform.home + offset, platform.limits.velocity, platform.limits.acceleration, scale=scale
    )


def test_driver_executes_a_trajectory_and_a_synergy_across_processes(endpoints, server):
    with endpoints.driver_class()(endpoints) as driver:
        state = driver.read_state()
        np.testing.assert_allclose(state.q, endpoints.home, atol=1e-3)
        for attempt in range(3):
            traj = move(endpoints, driver.read_state().q)
            try:
                motion = driver.execute(traj)
                break
            except DriverError as exc:  # the simulated robot shares this machine: a stall of it is no driver bug
                if attempt == 2 or not robot_side_stalled(exc):
                    raise
                time.sleep(0.5)
        assert motion.done and motion.error is None and motion.progress == 1.0
        np.testing.assert_allclose(driver.read_state().q, traj.q[-1], atol=2e-3)
        if "hand" in endpoints.config.driver.transports:
            g = endpoints.gripper
            synergy = g.default_synergy
            driver.command_gripper(synergy, 0.5, duration=1.0)
            target = g.actuated_targets(synergy, "preshape")
            closed = g.actuated_targets(synergy, "close")
            expected = {j: 0.5 * (target[j] + closed[j]) for j in g.actuated}
            measured = driver.read_state().gripper
            for j in g.actuated:
                assert measured[j] == pytest.approx(expected[j], abs=0.02), j
        assert sum(driver.rejected.values()) == 0


def test_status_loss_mid_trajectory_raises_within_200ms(endpoints, server):
    with endpoints.driver_class()(endpoints) as driver:
        state = driver.read_state()
        traj = move(endpoints, state.q, offset=0.8, scale=0.2)
        motion = driver.execute(traj, blocking=False)
        time.sleep(0.3)
        assert not motion.done
        server.kill()
        t_kill = time.monotonic()
        with pytest.raises(DriverError, match="status lost"):
            motion.wait(timeout=2.0)
        assert time.monotonic() - t_kill <= 0.2
        with pytest.raises(DriverError, match=r"old|no state"):
            driver.read_state()


def test_driver_reconnects_after_a_server_restart(endpoints, server):
    with endpoints.driver_class()(endpoints) as driver:
        driver.read_state()
        server.kill()
        time.sleep(0.3)
        with pytest.raises(DriverError):
            driver.read_state()
        server.start()
        deadline = time.monotonic() + 10
        while True:
            try:
                state = driver.read_state()
                break
            except DriverError:
                assert time.monotonic() < deadline, "driver did not reconnect"
                time.sleep(0.05)
        time.sleep(0.1)
        motion = driver.execute(move(endpoints, state.q, offset=0.1))
        assert motion.error is None


DRIVER_SCRIPT = """
import sys, time
from qdgrasp.platforms import load_platform
from qdgrasp.sim.process import SimServerProcess, private_endpoints
from qdgrasp.platforms.trajectory import JointTrajectory
p = load_platform({folder!r}).with_endpoints(lcm_url={url!r}, can_channel={channel!r})
d = p.driver_class()(p)
d.connect()
s = d.read_state()
d.execute(JointTrajectory.linear(s.q, p.home + 0.8, p.limits.velocity, p.limits.acceleration, scale=0.2),
          blocking=False)
print("moving", flush=True)
time.sleep(60)
"""


def test_server_watchdog_stops_the_arm_when_commands_stop(endpoints, server):
    arm = endpoints.config.driver.transports["arm"]
    hand = endpoints.config.driver.transports.get("hand")
    script = textwrap.dedent(DRIVER_SCRIPT).format(
        folder=str(endpoints.folder), url=arm.url, channel=getattr(hand, "channel", None)
    )
    client = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert client.stdout.readline().strip() == "moving"
        time.sleep(0.4)
        velocities = _watch_status(endpoints, 0.2)
        assert max(np.abs(v).max() for _, v in velocities) > 0.05, "the arm should be moving"
        client.kill()
        client.wait()
        t_kill = time.monotonic()
        time.sleep(0.6)
        after = _watch_status(endpoints, 0.3)
        assert after, "the server must keep publishing its status"
        assert max(np.abs(v).max() for _, v in after) < 0.02, "the watchdog should have stopped the arm"
        assert time.monotonic() - t_kill < 2.0
    finally:
        client.kill()


def _watch_status(platform, seconds: float) -> list[tuple[float, np.ndarray]]:
    from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_panda_status
    from qdgrasp.platforms.transports.lcmtypes.qdgrasp_lcm import lcmt_joint_status

    arm = platform.config.driver.transports["arm"]
    lcm_type = lcmt_panda_status if arm.protocol == "drake_panda" else lcmt_joint_status
    field = "joint_velocity" if arm.protocol == "drake_panda" else "velocity"
    out = []
    bus = LcmBus(arm.url)
    bus.subscribe(arm.status_channel, lcm_type, lambda m: out.append((time.monotonic(), np.array(getattr(m, field)))))
    bus.start()
    time.sleep(seconds)
    bus.close()
    return out


def test_foreign_and_malformed_messages_are_counted_not_fatal(endpoints, server):
    import can

    from qdgrasp.platforms.transports.lcmtypes.qdgrasp_lcm import lcmt_joint_command, lcmt_joint_status

    arm = endpoints.config.driver.transports["arm"]
    hand = endpoints.config.driver.transports.get("hand")
    with endpoints.driver_class()(endpoints) as driver:
        state = driver.read_state()
        noise = LcmBus(arm.url)
        wrong = lcmt_joint_status()
        wrong.num_joints = endpoints.n_arm + 3
        wrong.position = wrong.velocity = wrong.effort = [0.0] * wrong.num_joints
        bad_cmd = lcmt_joint_command()
        bad_cmd.num_joints = 2
        bad_cmd.position = bad_cmd.velocity = [9.0, 9.0]
        for _ in range(20):
            noise.lc.publish(arm.status_channel, b"\x00garbage bytes, not LCM")
            noise.lc.publish(arm.status_channel, wrong.encode())
            noise.lc.publish(arm.command_channel, b"\xff" * 40)
            noise.lc.publish(arm.command_channel, bad_cmd.encode())
            time.sleep(0.002)  # a burst would overflow the socket buffers: then loss, not rejection, is tested
        if hand is not None and hand.kind == "can":
            bus = can.Bus(interface=hand.interface, channel=hand.channel)
            for frame in (
                can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False),
                can.Message(arbitration_id=hand.node_ids["status"], data=b"\x01\x02\x03", is_extended_id=False),
                can.Message(
                    arbitration_id=hand.node_ids["status"],  # bad checksum
                    data=b"\x10\x20\x30\x40\x50\x00\x01\x99",
                    is_extended_id=False,
                ),
            ):
                for _ in range(5):
                    bus.send(frame)
                    time.sleep(0.002)
            time.sleep(0.2)
            bus.shutdown()
        noise.close()
        time.sleep(0.2)
        assert driver.rejected.get(arm.status_channel, 0) >= 36  # 40 sent over UDP
        if hand is not None and hand.kind == "can":
            assert driver.rejected.get("0x123", 0) >= 5
            assert driver.rejected.get(f"0x{hand.node_ids['status']:x}", 0) >= 10
        # still fully working: fresh state, and a motion completes
        np.testing.assert_allclose(driver.read_state().q, state.q, atol=2e-3)
        assert driver.execute(move(endpoints, driver.read_state().q, offset=0.1)).error is None
    stats = server.stop()
    assert "status_sent" in stats


def test_halting_a_motion_holds_the_arm(endpoints, server):
    with endpoints.driver_class()(endpoints) as driver:
        motion = driver.execute(move(endpoints, driver.read_state().q, offset=0.8, scale=0.2), blocking=False)
        time.sleep(0.4)
        motion.cancel()
        assert motion.done and motion.cancelled
        time.sleep(0.3)
        q1 = driver.read_state().q
        time.sleep(0.3)
        np.testing.assert_allclose(driver.read_state().q, q1, atol=1e-3)
        assert 0.0 < motion.progress < 1.0

"""Issue 12, items 2 and 3: one status source per transport, and a fault on any transport stops the robot.

The real drivers against ``qdgrasp sim-server`` in another process (loopback, private endpoints); the faults come
from other processes too (a second publisher, a second sim-server) or from the robot side itself (SIGUSR1: the
hand reports a fault, SIGUSR2: the SIH heartbeat says STOPPED, SIGTERM, SIGKILL and a restart). Every wait is
bounded; no assertion is about wall-clock time (the fault-to-stop times are in bench/faults.py).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from qdgrasp.errors import DriverError
from qdgrasp.platforms.registry import PROTOCOLS, load_ref
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.platforms.transports import sih_can
from qdgrasp.platforms.transports.source import StatusGuard


def _has_hand(platform) -> bool:
    return "hand" in platform.config.driver.transports


def _slow_move(platform, q_from, offset=0.8):
    return JointTrajectory.linear(
        q_from, platform.home + offset, platform.limits.velocity, platform.limits.acceleration, scale=0.2
    )


def _until(predicate, seconds: float = 10.0, what: str = "condition"):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"{what} not reached within {seconds} s")


def _state_or_none(driver):
    try:
        return driver.read_state()
    except DriverError:
        return None


def _assert_streaming_stopped(driver) -> None:
    """No arm command leaves the driver any more (the robot's watchdog stops the arm)."""
    channel = driver.platform.config.driver.transports["arm"].command_channel
    time.sleep(0.1)  # the tick that saw the fault has finished
    before = driver.arm.bus.sent[channel]
    time.sleep(0.3)
    assert driver.arm.bus.sent[channel] == before, "the driver still streams arm commands after the fault"


def _failed_motion(driver, platform, inject) -> DriverError:
    """Start a slow arm motion, call ``inject()`` while it runs, return the DriverError it ended with."""
    motion = driver.execute(_slow_move(platform, driver.read_state().q), blocking=False)
    _until(lambda: motion.progress > 0.05, what="motion under way")
    inject()
    with pytest.raises(DriverError) as err:
        motion.wait(timeout=10.0)
    assert 0.0 < motion.progress < 1.0
    return err.value


# -- item 2: one status source ------------------------------------------------------------------------------------
SECOND_PUBLISHER = """
import sys, time
import numpy as np
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.transports.links import open_link
p = load_platform({folder!r}).with_endpoints(lcm_url={url!r}, can_channel={channel!r})
link = open_link(p.config.driver.transports["arm"], p.n_arm, server=True)
q = p.home.copy()
q[0] += {offset!r}
z = np.zeros(p.n_arm)
print("ready", flush=True)
sys.stdin.readline()  # 'go': started beforehand, so that a slow start on a loaded machine delays nothing
end = time.monotonic() + {seconds!r}
while time.monotonic() < end:
    link.publish(q, z, q, z, False)
    time.sleep(0.001)
link.close()
"""


def _second_publisher(platform, offset: float, seconds: float) -> subprocess.Popen:
    """Another process that publishes a robot's status on the arm's status channel (its own robot clock) for
    ``seconds`` once told 'go' on its stdin."""
    hand = platform.config.driver.transports.get("hand")
    script = textwrap.dedent(SECOND_PUBLISHER).format(
        folder=str(platform.folder),
        url=platform.config.driver.transports["arm"].url,
        channel=getattr(hand, "channel", None),
        offset=offset,
        seconds=seconds,
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


@pytest.mark.parametrize("offset", [0.4, 0.0], ids=["false-state", "same-state"])
def test_a_second_publisher_on_the_arm_status_channel_stops_the_robot(endpoints, server, offset):
    """The issue's reproduction: a second publisher made the FR3 driver plan from a false state. Same-state: it
    publishes exactly the robot's home, so only its clock (and rate) give it away."""
    publisher = _second_publisher(endpoints, offset, seconds=3.0)
    with endpoints.driver_class()(endpoints) as driver:
        try:

            def inject():
                publisher.stdin.write("go\n")
                publisher.stdin.flush()

            err = _failed_motion(driver, endpoints, inject)
            assert "arm: " in str(err) and "second publisher" in str(err), err
            _assert_streaming_stopped(driver)
            publisher.wait(timeout=10)
            time.sleep(0.2)  # only the real robot publishes now: the fault stays latched until reconnect
            with pytest.raises(DriverError, match="second publisher"):
                driver.read_state()
            with pytest.raises(DriverError, match="second publisher"):
                driver.execute(_slow_move(endpoints, endpoints.home))
        finally:
            publisher.kill()
    with endpoints.driver_class()(endpoints) as driver:  # a reconnect latches the one robot again
        assert driver.execute(_slow_move(endpoints, driver.read_state().q, offset=0.05)).error is None


def test_a_second_sim_server_on_the_same_endpoints_refuses_to_start(endpoints, server):
    args = [sys.executable, "-m", "qdgrasp.skills.cli", "sim-server", "--platform", str(endpoints.folder)]
    for t in endpoints.config.driver.transports.values():
        args += ["--lcm-url", t.url] if t.kind == "lcm" else ["--can-channel", t.channel]
    second = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert second.returncode == 2, second.stdout + second.stderr
    assert "already publishing" in second.stderr and "refusing" in second.stderr
    assert "ready" not in second.stdout
    with endpoints.driver_class()(endpoints) as driver:  # the first one is untouched
        assert driver.execute(_slow_move(endpoints, driver.read_state().q, offset=0.05)).error is None


def test_status_guard_catches_each_sign_of_a_second_source():
    """The rules themselves, on statuses whose clock and spacing are given exactly (1 kHz nominal)."""
    v = np.full(2, 2.0)

    def fresh():
        return StatusGuard("test", v, rate=1000.0, lost_after=0.15)

    g, q = fresh(), np.zeros(2)
    for k in range(2000):  # one robot at its nominal rate, moving at v_max: fine
        assert g.check(1.0 + k * 1e-3, q + 2.0 * k * 1e-3, now=k * 1e-3) is None
    g = fresh()
    g.check(5.0, q, now=0.0)
    assert "went back" in g.check(4.0, q, now=0.001)
    assert "went back" in g.check(6.0, q, now=0.002), "latched until reconnect"
    g = fresh()
    g.check(5.0, q, now=0.0)
    assert "jumped" in g.check(5.001, q + np.array([0.0, 0.4]), now=0.001)
    g = fresh()
    faults = [g.check(1.0 + k * 0.5e-3, q, now=k * 0.5e-3) for k in range(1000)]  # 2 kHz: twice the rate
    assert faults[-1] is not None and "nominal" in faults[-1]
    g = fresh()
    g.check(5.0, q, now=0.0)
    assert g.check(0.5, q + 1.0, now=1.0) is None and g.epoch == 2, "silence, then a restarted robot"
    assert g.came_back == "1.000 s without a status, the robot's clock -4.500 s"
    g = fresh()
    g.check(5.0, q, now=0.0)
    assert g.check(5.001, q, now=1.0) is None and g.epoch == 1, "we were starved: the robot's clock ran on"
    g = fresh()
    g.check(5.0, q, now=0.0)
    assert g.check(5.4, q, now=0.4) is None and g.epoch == 1, "a starved robot side (both clocks ran on) is no restart"
    g = fresh()
    g.check(5.0, q, now=0.0)
    assert g.check(7.0, q, now=2.0) is None and g.epoch == 2, "a silence longer than any restart: a new source"


def test_what_a_client_received_before_its_guard_is_forgotten(endpoints, server):
    """A client link receives from its construction on; ``open_link`` installs the guard just after. A status
    admitted unguarded in between would be a state no guard saw, and the guard's first status would count as a
    restart: once, in the full suite, a motion started from such a state was aborted ('status came back after a
    silence') with no silence at all."""
    arm = endpoints.config.driver.transports["arm"]
    cls = load_ref(PROTOCOLS.get(arm.protocol).client)
    link = cls(arm, endpoints.n_arm)
    try:
        _until(lambda: link.latest, what="an unguarded status")
        link.guard_with(StatusGuard(link.where, endpoints.limits.velocity, cls.STATUS_RATE, arm.status_timeout))
        assert link.latest is None and link.epoch == 0
        _until(lambda: link.latest, what="a guarded status")
        assert link.epoch == 1 and link.came_back == "", "the guard's first status is the robot's first"
    finally:
        link.close()


# -- item 3: every transport's fault stops the robot ---------------------------------------------------------------
def test_a_hand_fault_during_an_arm_motion_fails_it_and_stops_the_arm(endpoints, server):
    if not _has_hand(endpoints):
        pytest.skip(f"{endpoints.name} has no hand transport")
    with endpoints.driver_class()(endpoints) as driver:
        err = _failed_motion(driver, endpoints, lambda: server.proc.send_signal(signal.SIGUSR1))
        assert "hand: " in str(err) and "fault" in str(err), err
        _assert_streaming_stopped(driver)
        with pytest.raises(DriverError, match="hand: "):
            driver.read_state()
        server.proc.send_signal(signal.SIGUSR1)  # the hand recovers: the driver holds again, nothing replayed
        state = _until(lambda: _state_or_none(driver), what="healthy state after the fault clears")
        assert driver.execute(_slow_move(endpoints, state.q, offset=0.05)).error is None


def test_injected_sih_fault_frames_fail_the_arm_motion(endpoints, server):
    """The issue's 806 FAULT frames on the hand's CAN bus during an arm motion (the motion completed at 100 %)."""
    import can

    hand = endpoints.config.driver.transports.get("hand")
    if hand is None or hand.kind != "can":
        pytest.skip(f"{endpoints.name} has no CAN hand")
    with endpoints.driver_class()(endpoints) as driver:
        bus = can.Bus(interface=hand.interface, channel=hand.channel, hop_limit=0)
        try:
            q = np.array(list(driver.read_state().gripper.values()))  # the hand's own state: no jump to see

            def inject():
                frame = sih_can.encode_status(driver.hand.scaling, q, sih_can.FLAG_FAULT, 0)
                for _ in range(20):
                    bus.send(can.Message(arbitration_id=hand.node_ids["status"], data=frame, is_extended_id=False))
                    time.sleep(0.005)

            err = _failed_motion(driver, endpoints, inject)
        finally:
            bus.shutdown()
        assert "hand: " in str(err), err
        # the real hand reports healthy again: the driver holds the arm where it is measured, it does not go on
        time.sleep(0.3)
        q1 = _until(lambda: _state_or_none(driver), what="healthy state").q
        time.sleep(0.3)
        np.testing.assert_allclose(_until(lambda: _state_or_none(driver), what="healthy state").q, q1, atol=2e-3)


def test_a_sih_heartbeat_saying_stopped_stops_the_arm(endpoints, server):
    hand = endpoints.config.driver.transports.get("hand")
    if hand is None or hand.protocol != "sih":
        pytest.skip(f"{endpoints.name} has no SIH hand")
    with endpoints.driver_class()(endpoints) as driver:
        err = _failed_motion(driver, endpoints, lambda: server.proc.send_signal(signal.SIGUSR2))
        assert "hand: heartbeat says STOPPED" in str(err), err
        _assert_streaming_stopped(driver)
        with pytest.raises(DriverError, match="STOPPED"):
            driver.command_gripper(endpoints.gripper.default_synergy, 1.0)


def test_a_sim_server_stopping_on_sigterm_fails_the_motion(endpoints, server):
    with endpoints.driver_class()(endpoints) as driver:
        err = _failed_motion(driver, endpoints, lambda: server.proc.send_signal(signal.SIGTERM))
        assert "arm: " in str(err) or "hand: " in str(err), err  # whichever says 'stopping' first
        server.proc.wait(timeout=10)
        _assert_streaming_stopped(driver)


def _farthest_gripper_command(platform, current: dict[str, float]) -> tuple[str, float, float]:
    """The synergy and closing whose target is farthest from the hand's current posture, and that distance."""
    g = platform.gripper
    best = ("", 0.0, -1.0)
    for name in g.synergy_names:
        for closing in (0.0, 1.0):
            posture = g.posture(name, closing)
            d = max(abs(posture[j] - current[j]) for j in g.actuated)
            if d > best[2]:
                best = (name, closing, d)
    return best


def test_nothing_moves_after_a_robot_side_restart(endpoints, server):
    """Before: the driver re-sent its old hand target to the restarted robot side (the fingers closed 1.5 s
    later without a new command); the arm hold must not be replayed either."""
    with endpoints.driver_class()(endpoints) as driver:
        state = driver.read_state()
        assert driver.execute(_slow_move(endpoints, state.q, offset=0.2)).error is None
        if _has_hand(endpoints):
            synergy, closing, distance = _farthest_gripper_command(endpoints, driver.read_state().gripper)
            assert distance > 0.02
            driver.command_gripper(synergy, closing, duration=0.5)
        server.kill()
        _until(lambda: _state_or_none(driver) is None, what="driver sees the robot side gone")
        server.start()
        first = _until(lambda: _state_or_none(driver), what="driver reconnected")
        time.sleep(2.0)  # longer than the 1.5 s the fingers took to close before the fix
        last = _until(lambda: _state_or_none(driver), what="state after the wait")
        np.testing.assert_allclose(first.q, endpoints.home, atol=2e-3)
        np.testing.assert_allclose(last.q, first.q, atol=2e-3, err_msg="the arm moved without a command")
        for j in first.gripper:
            assert last.gripper[j] == pytest.approx(first.gripper[j], abs=0.02), f"{j} moved without a command"

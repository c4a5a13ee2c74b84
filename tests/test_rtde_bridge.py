"""The UR RTDE bridge end to end: the ur5_sih driver (unmodified) -> LCM -> ``qdgrasp bridge ur-rtde`` -> ur-rtde
-> a fake UR controller in another process (tests/ur_fake.py), which speaks UR's RTDE, dashboard and script
protocols. The hand is served over CAN by its own process, so every fault seen here is the arm's.

Each process gets a random 127/8 address (ur-rtde's ports are fixed) and private LCM/CAN endpoints; every wait is
bounded and every process killed. A motion aborted because a process on this loaded machine stalled (the driver's
status timeout, rightly) is retried with fresh processes (``robot_side_stalled``).
"""

from __future__ import annotations

import os
import queue
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from qdgrasp.errors import DriverError
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.bridges.ur_rtde import SAFETY_MODES, robot_trouble
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.sim.process import private_endpoints

from robot_side import robot_side_stalled

rtde_receive = pytest.importorskip("rtde_receive", reason="ur-rtde (the test extra) is not installed")

FAKE = str(Path(__file__).with_name("ur_fake.py"))
TRIES = 3
STOPPED = 1  # RTDE runtime_state
OFFSET = np.array([0.3, -0.2, 0.25, 0.2, -0.3, 0.4])


class Child:
    """A process whose output lines are collected; ``wait_for`` a line, bounded."""

    def __init__(self, args: list[str]):
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._new: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            self._new.put(line)
        self._new.put(None)

    def wait_for(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            try:
                if self._new.get(timeout=max(0.01, deadline - time.monotonic())) is None:
                    break
            except queue.Empty:
                pass
            if time.monotonic() > deadline:
                break
        assert any(text in line for line in self.lines), f"no {text!r} within {timeout} s:\n" + self.output

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def exit_code(self, timeout: float) -> int:
        self.proc.wait(timeout=timeout)
        time.sleep(0.1)  # the reader thread's last lines
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


class Rig:
    """Fake controller + hand + bridge + the real ur5_sih driver, connected; ``observer``: an independent ur-rtde
    receive interface on the fake controller (what the arm really does)."""

    def __init__(self, driver: bool = True):
        self.platform = private_endpoints(load_platform("ur5_sih"))
        rng = random.Random(os.getpid() * 104729 + time.monotonic_ns())
        self.host = f"127.{rng.randrange(16, 250)}.{rng.randrange(1, 250)}.{rng.randrange(2, 250)}"
        arm, hand = (self.platform.config.driver.transports[k] for k in ("arm", "hand"))
        parent = ["--parent", str(os.getpid())]
        self.children: list[Child] = []
        self.driver = self.observer = None
        try:
            self.fake = self._start([sys.executable, FAKE, *parent, "arm", "--host", self.host], "ready")
            self.hand = self._start(
                [
                    sys.executable,
                    FAKE,
                    *parent,
                    "hand",
                    "--platform",
                    str(self.platform.folder),
                    "--can-channel",
                    hand.channel,
                ],
                "ready",
            )
            cli = "import sys; from qdgrasp.sim.process import die_with_parent; die_with_parent(int(sys.argv[1]))\n"
            cli += "from qdgrasp.skills.cli import main; sys.exit(main(sys.argv[2:]))"
            self.bridge = self._start(
                [
                    sys.executable,
                    "-c",
                    cli,
                    str(os.getpid()),
                    "bridge",
                    "ur-rtde",
                    "--platform",
                    str(self.platform.folder),
                    "--robot-ip",
                    self.host,
                    "--lcm-url",
                    arm.url,
                ],
                "ur-rtde bridge: ready",
            )
            self.observer = rtde_receive.RTDEReceiveInterface(
                self.host, -1.0, ["timestamp", "actual_q", "actual_qd", "runtime_state"]
            )
            if driver:
                self.driver = self.platform.driver_class()(self.platform)
                self.driver.connect()
        except BaseException:
            self.close()
            raise

    def _start(self, args: list[str], ready: str) -> Child:
        child = Child(args)
        self.children.append(child)
        child.wait_for(ready, 60.0)
        return child

    def move(self, q_from, q_to, scale: float, blocking: bool = True):
        lim = self.platform.limits
        traj = JointTrajectory.linear(q_from, q_to, lim.velocity, lim.acceleration, scale=scale)
        return self.driver.execute(traj, blocking=blocking)

    def arm_q(self) -> np.ndarray:
        return np.array(self.observer.getActualQ())

    def wait_moving(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while np.abs(self.observer.getActualQd()).max() < 0.05:
            assert time.monotonic() < deadline, "the fake arm never moved"
            time.sleep(0.01)

    def wait_still(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while np.abs(self.observer.getActualQd()).max() > 1e-9:
            assert time.monotonic() < deadline, "the fake arm did not stop"
            time.sleep(0.01)

    def close(self) -> None:
        if self.driver is not None:
            self.driver.close()
        if self.observer is not None:
            self.observer.disconnect()
            self.observer = None  # its destructor runs now: it sleeps 0.5 s holding this process (ur-rtde)
        for child in reversed(self.children):
            child.kill()


def stalled(exc: DriverError) -> bool:
    """A robot side that went quiet: a motion aborted on it, or a state read while it was (``read_state``)."""
    return robot_side_stalled(exc) or "connection lost?" in str(exc)


def attempt(scenario):
    """Run ``scenario(rig)`` on fresh processes, again (up to TRIES) when a stalled process aborted it."""
    for i in range(TRIES):
        rig = None
        try:
            rig = Rig()
            return scenario(rig)
        except DriverError as exc:
            if not stalled(exc) or i == TRIES - 1:
                raise
        finally:
            if rig is not None:
                rig.close()


def _check(motion) -> None:
    """Raise the motion's error (a DriverError), so that ``attempt`` retries a stall."""
    if motion.error is not None:
        raise DriverError(str(motion.error))


def test_a_trajectory_streamed_through_the_bridge_ends_where_commanded_and_silence_stops_the_script():
    def scenario(rig: Rig):
        start = rig.driver.read_state().q
        assert np.allclose(start, rig.arm_q(), atol=1e-6), "the driver must see the fake arm's position"
        target = start + OFFSET
        _check(rig.move(start, target, scale=0.5))
        rig.wait_still()
        assert np.allclose(rig.arm_q(), target, atol=1e-3), (rig.arm_q(), target)
        assert np.allclose(rig.driver.read_state().q, target, atol=1e-3)
        rig.driver.close()  # the driver goes: commands stop; the bridge stops the script and exits
        rig.driver = None
        assert rig.bridge.exit_code(30.0) == 0, rig.bridge.output
        assert "commands stopped" in rig.bridge.output
        deadline = time.monotonic() + 10.0
        while rig.observer.getRuntimeState() != STOPPED:
            assert time.monotonic() < deadline, "stopScript did not stop the control script"
            time.sleep(0.01)
        assert np.allclose(rig.arm_q(), target, atol=1e-3), "the arm must stay where it was"

    attempt(scenario)


@pytest.mark.parametrize(
    ("stop", "name"), [(signal.SIGUSR1, "protective stop"), (signal.SIGUSR2, "robot emergency stop")]
)
def test_a_safety_stop_mid_motion_faults_the_driver_and_stops_the_bridge(stop, name):
    def scenario(rig: Rig):
        start = rig.driver.read_state().q
        target = start + OFFSET
        motion = rig.move(start, target, scale=0.2, blocking=False)
        rig.wait_moving()
        rig.fake.proc.send_signal(stop)
        with pytest.raises(DriverError) as err:
            motion.wait(timeout=30.0)
        if stalled(err.value) and name not in rig.bridge.output:
            raise err.value
        assert f"robot reports a fault: controller safety mode: {name}" in str(err.value)  # the reason, on LCM
        rig.bridge.wait_for(f"FAULT: controller safety mode: {name}; servoing stopped", 10.0)
        assert rig.bridge.exit_code(30.0) == 1, rig.bridge.output
        rig.wait_still()
        assert not np.allclose(rig.arm_q(), target, atol=0.05), "the arm should have stopped short of the target"
        with pytest.raises(DriverError):
            rig.driver.read_state()  # no robot side now: the driver keeps saying so

    attempt(scenario)


def test_the_controller_killed_mid_motion_faults_the_driver_and_the_bridge_exits():
    def scenario(rig: Rig):
        start = rig.driver.read_state().q
        motion = rig.move(start, start + OFFSET, scale=0.2, blocking=False)
        rig.wait_moving()
        rig.fake.kill()  # (the observer is left connected: its disconnect() holds this process for 0.5 s)
        with pytest.raises(DriverError) as err:
            motion.wait(timeout=30.0)
        assert "arm:" in str(err.value)
        assert rig.bridge.exit_code(30.0) == 1, rig.bridge.output
        faults = [line for line in rig.bridge.lines if "FAULT:" in line]
        assert len(faults) == 1 and ("lost connection to the controller" in faults[0] or "no data from" in faults[0])
        assert "Traceback" not in rig.bridge.output

    attempt(scenario)


def test_the_bridge_killed_mid_motion_faults_the_driver_and_the_controller_watchdog_stops_the_script():
    def scenario(rig: Rig):
        start = rig.driver.read_state().q
        motion = rig.move(start, start + OFFSET, scale=0.2, blocking=False)
        rig.wait_moving()
        rig.bridge.kill()
        with pytest.raises(DriverError) as err:
            motion.wait(timeout=30.0)
        assert "arm: status lost" in str(err.value)
        rig.wait_still()
        deadline = time.monotonic() + 10.0
        while rig.observer.getRuntimeState() != STOPPED:
            assert time.monotonic() < deadline, "the controller's RTDE watchdog did not stop the control script"
            time.sleep(0.01)
        rig.fake.wait_for("watchdog stopped the program", 5.0)

    attempt(scenario)


@pytest.mark.parametrize("mode", sorted(SAFETY_MODES))
def test_every_safety_mode_but_normal_and_reduced_is_a_fault_named_after_it(mode):
    assert robot_trouble(mode, 7, True) == f"controller safety mode: {SAFETY_MODES[mode]}"
    assert robot_trouble(1, 7, True) == robot_trouble(2, 7, True) == ""
    assert "power off" in robot_trouble(1, 3, True)
    assert "control script stopped" in robot_trouble(1, 7, False)


def test_a_command_far_from_the_arm_is_refused_and_never_reaches_the_controller():
    """A command the simulator would refuse (a jump of 1 rad from where the arm is) latches a fault in the bridge;
    no servoJ is sent, the arm stays, and the status says fault."""
    from qdgrasp.platforms.transports.links import open_link

    rig = Rig(driver=False)
    try:
        arm = rig.platform.config.driver.transports["arm"]
        client = open_link(arm, rig.platform.n_arm)
        try:
            q0 = rig.arm_q()
            deadline = time.monotonic() + 20.0
            while "FAULT" not in rig.bridge.output and time.monotonic() < deadline:
                client.send(q0 + np.array([1.0, 0, 0, 0, 0, 0]), np.zeros(6))
                time.sleep(0.004)
            assert "FAULT: command refused" in rig.bridge.output, rig.bridge.output
            deadline = time.monotonic() + 10.0
            while client.latest is None or client.latest.healthy:  # the status says so, within a status period
                assert time.monotonic() < deadline, "no fault status after the refusal"
                time.sleep(0.005)
        finally:
            client.close()
        assert rig.bridge.exit_code(30.0) == 1  # commands stopped after the fault
        assert not any(line.startswith("servo ") for line in rig.fake.lines), "no servoJ may reach the controller"
        assert np.allclose(rig.arm_q(), q0, atol=1e-9)
    finally:
        rig.close()


def test_the_bridge_refuses_endpoints_where_another_robot_side_publishes():
    from qdgrasp.platforms.bridges.ur_rtde import UrRtdeBridge
    from qdgrasp.platforms.transports.links import open_link

    platform = private_endpoints(load_platform("ur5_sih"))
    arm = platform.config.driver.transports["arm"]
    other = open_link(arm, platform.n_arm, server=True)
    stop = threading.Event()

    def publish():
        while not stop.wait(0.002):
            q = np.zeros(platform.n_arm)
            other.publish(q, q, q, q, False)

    publisher = threading.Thread(target=publish, daemon=True)
    publisher.start()
    try:
        with pytest.raises(DriverError, match="another robot side already publishes status"):
            UrRtdeBridge(platform, "127.0.0.1")  # refused before any connection to a controller
    finally:
        stop.set()
        publisher.join()
        other.close()


def test_the_bridge_command_says_what_is_wrong(platform, capsys):
    """Over every platform: a ``joint`` LCM arm gets as far as the controller (nobody serves loopback's 30004); any
    other arm is refused, naming its protocol."""
    from qdgrasp.skills.cli import main

    arm = platform.config.driver.transports["arm"]
    joint = arm.kind == "lcm" and arm.protocol == "joint"
    expected = "port 30004 unreachable" if joint else "must be an LCM 'joint' endpoint for the UR RTDE bridge"
    p = private_endpoints(platform)
    url = ["--lcm-url", p.config.driver.transports["arm"].url] if arm.kind == "lcm" else []
    assert main(["bridge", "ur-rtde", "--platform", str(p.folder), "--robot-ip", "127.0.0.1", *url]) == 2
    assert expected in capsys.readouterr().err


def test_a_joint_fault_reason_reaches_the_driver_and_a_peer_without_one_still_faults():
    """The reason travels on the status channel's ``_FAULT`` companion with the status's utime; a robot side that
    sends only the status (an older bridge) is still a fault, named generically."""
    from qdgrasp.platforms.transports.links import open_link

    platform = private_endpoints(load_platform("ur5_sih"))
    arm = platform.config.driver.transports["arm"]
    n = platform.n_arm
    server, client = open_link(arm, n, server=True), open_link(arm, n)

    def received(step: int, **kwargs):
        """The status the client holds once it has one of this step (its own positions: no earlier one counts)."""
        q = np.full(n, 0.01 * step)
        deadline = time.monotonic() + 30.0
        while client.latest is None or not np.allclose(client.latest.q, q):
            assert time.monotonic() < deadline, "no status received"
            server.publish(q, q * 0, q, q * 0, False, **kwargs)
            time.sleep(0.02)
        return client.latest

    try:
        assert received(1).healthy and received(1).message == ""
        bad = received(2, healthy=False, reason="controller safety mode: protective stop\n(pendant)")
        assert not bad.healthy
        assert bad.message == "robot reports a fault: controller safety mode: protective stop (pendant)"
        old = received(3, healthy=False)  # no reason sent: the one heard before belongs to another status
        assert not old.healthy and old.message == "robot reports a fault"
    finally:
        client.close()
        server.close()

"""The ``joint`` LCM protocol's robot side on a Universal Robots controller: ``qdgrasp bridge ur-rtde``.

The ur5_sih driver speaks the project's own joint messages (``lcmt_joint_command`` / ``lcmt_joint_status``); a UR
controller speaks RTDE. This process sits where ``qdgrasp sim-server`` sits in simulation, with the same
``JointLcmServer`` end of the protocol: each new command from LCM goes to the controller as one ``servoJ`` of
``ur-rtde`` (extra ``ur``; at the driver's command rate, since the driver streams at it), and each new RTDE state
package (``actual_q``, ``actual_qd``: 125 Hz on a CB3, 500 Hz on an e-Series) is published as the arm's status.

Safety, so that the driver's own checks see what the robot sees:

- each command is checked as the simulator checks it (``check_command``: limits, the step from the last one
  accepted, the first one from the measured position); a refused command latches a fault;
- the controller's safety mode (protective stop, emergency stop, safeguard stop, ...), a robot mode other than
  RUNNING, a control script that stopped (pendant stop, local mode) or a lost connection are published as a
  fault status, so that the driver stops streaming (``driver_fault``), with the reason on the status's fault
  channel (``lcmt_joint_fault``: the driver's failure message names it) and printed once here;
- no fresh command, no motion: servoJ only for a command younger than the arm's ``status_timeout``. When commands
  stop after they began (the driver closed or faulted), on SIGINT/SIGTERM, or on a fault once the driver has
  stopped, it calls servoStop and stopScript and exits: a restarted driver needs a restarted bridge, which holds
  where the arm is until the first command.
"""

from __future__ import annotations

import argparse
import signal
import socket
import sys
import time
from typing import TYPE_CHECKING

import numpy as np

from qdgrasp.errors import ConfigError, DriverError, QDGraspError
from qdgrasp.platforms.trajectory import TrajectoryError, check_command
from qdgrasp.platforms.transports.links import JointSample, open_link, someone_publishing
from qdgrasp.stopflag import StopFlag

if TYPE_CHECKING:
    from qdgrasp.platforms.platform import Platform

SERVO_TIME = 0.008  # s: servoJ's t, one CB3 controller period (an e-Series accepts it too)
LOOKAHEAD = 0.1  # s: servoJ's lookahead_time, in [0.03, 0.2]
GAIN = 300.0  # servoJ's proportional gain, in [100, 2000]
WATCHDOG_HZ = 2.0  # the controller stops the control script when the bridge writes nothing for 1 / this
RTDE_PORT, DASHBOARD_PORT = 30004, 29999  # fixed in ur-rtde
CONNECT_TIMEOUT = 3.0  # s
CAUSE_WAIT = 0.05  # s of state packages read for the cause of a refused servoJ (6 on a CB3): below status_timeout
VARIABLES = ["timestamp", "actual_q", "actual_qd", "robot_mode", "safety_mode", "runtime_state", "robot_status_bits"]

ROBOT_RUNNING = 7
PROGRAM_RUNNING = 1 << 1  # robot_status_bits
ROBOT_MODES = {  # RTDE robot_mode (UR's RTDE guide)
    -1: "no controller",
    0: "disconnected",
    1: "confirm safety",
    2: "booting",
    3: "power off",
    4: "power on",
    5: "idle (brakes engaged)",
    6: "backdrive",
    8: "updating firmware",
}
SAFETY_OK = (1, 2)  # normal, reduced
SAFETY_MODES = {  # RTDE safety_mode
    3: "protective stop",
    4: "recovery mode",
    5: "safeguard stop",
    6: "system emergency stop",
    7: "robot emergency stop",
    8: "safety violation",
    9: "safety fault",
    10: "validate joint id",
    11: "undefined safety mode",
    12: "automatic mode safeguard stop",
    13: "three-position enabling stop",
}


def robot_trouble(safety_mode: int, robot_mode: int, program_running: bool) -> str:
    """Why the controller cannot follow servoJ now ('' when it can), most specific reason first."""
    if safety_mode not in SAFETY_OK:
        return f"controller safety mode: {SAFETY_MODES.get(safety_mode, f'unknown ({safety_mode})')}"
    if robot_mode != ROBOT_RUNNING:
        return f"controller robot mode: {ROBOT_MODES.get(robot_mode, f'unknown ({robot_mode})')}, not running"
    if not program_running:
        return "the control script stopped on the controller (pendant stop, local mode, or another program?)"
    return ""


def reach(robot_ip: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """DriverError unless the controller's RTDE and dashboard ports accept a connection within ``timeout``:
    ur-rtde's own connect waits for the operating system's TCP timeout (minutes) on an address nobody answers."""
    for port in (RTDE_PORT, DASHBOARD_PORT):
        try:
            socket.create_connection((robot_ip, port), timeout=timeout).close()
        except OSError as exc:
            why = f"UR controller {robot_ip}: port {port} unreachable ({exc}); check the address and the cable"
            raise DriverError(why) from None


class UrRtdeBridge:
    """One platform's arm endpoint (its ``joint`` LCM transport) bridged to the UR controller at ``robot_ip``."""

    def __init__(
        self,
        platform: Platform,
        robot_ip: str,
        *,
        servo_time: float = SERVO_TIME,
        lookahead: float = LOOKAHEAD,
        gain: float = GAIN,
        watchdog_hz: float = WATCHDOG_HZ,
    ):
        try:  # an optional extra
            import rtde_control
            import rtde_receive
        except ImportError:
            raise QDGraspError("the UR RTDE bridge needs ur-rtde: pip install 'qdgrasp[ur]'") from None
        arm = platform.config.driver.transports.get("arm")
        if arm is None or arm.kind != "lcm" or arm.protocol != "joint":
            raise ConfigError(
                f"{platform.name}: driver.transports.arm must be an LCM 'joint' endpoint for the UR RTDE bridge "
                f"(it is {None if arm is None else f'{arm.kind} {arm.protocol}'})",
                field="driver.transports.arm",
            )
        if someone_publishing(arm):  # two robot sides on one channel: the driver would follow a mix of both
            raise DriverError(f"another robot side already publishes status on {arm.url} {arm.status_channel}")
        self.platform, self.robot_ip = platform, robot_ip
        self.servo = (servo_time, lookahead, gain)
        self.timeout = float(arm.status_timeout)
        self.period = 1.0 / platform.config.driver.command_rate
        self.stop_event = StopFlag()  # set by a signal handler too: no lock
        self.stats = {"servoj": 0, "status_sent": 0, "refused": 0}
        reach(robot_ip)
        try:
            self.receive = rtde_receive.RTDEReceiveInterface(robot_ip, -1.0, VARIABLES)
        except RuntimeError as exc:
            raise DriverError(f"UR controller {robot_ip}: RTDE receive interface failed: {exc}") from None
        try:
            self.control = rtde_control.RTDEControlInterface(robot_ip)
        except RuntimeError as exc:  # e.g. "ur_rtde: Please enable remote control on the robot!"
            self.receive.disconnect()
            raise DriverError(f"UR controller {robot_ip}: RTDE control interface failed: {exc}") from None
        if not self.control.setWatchdog(watchdog_hz):
            self.control.disconnect()
            self.receive.disconnect()
            raise DriverError(f"UR controller {robot_ip}: setWatchdog({watchdog_hz}) refused")
        self.link = open_link(arm, platform.n_arm, server=True)
        self.fault: str | None = None
        self._servoing = False

    def _say(self, text: str) -> None:
        print(f"ur-rtde bridge: {text}", file=sys.stderr, flush=True)

    def _read(self) -> tuple:
        """(timestamp, q, dq, trouble) from the receive interface; trouble names a lost connection too."""
        r = self.receive
        try:
            if not (r.isConnected() and self.control.isConnected()):  # before any call that would reconnect (4 s)
                return None, None, None, f"lost connection to the controller {self.robot_ip}"
            # all three from one RTDE package: the control interface's own stream may show the stopped script first
            running = bool(r.getRobotStatus() & PROGRAM_RUNNING)
            why = robot_trouble(r.getSafetyMode(), r.getRobotMode(), running)
            return r.getTimestamp(), r.getActualQ(), r.getActualQd(), why
        except RuntimeError as exc:
            return None, None, None, f"lost connection to the controller {self.robot_ip}: {exc}"

    def _latch(self, why: str) -> None:
        if self.fault is None:
            self.fault = why
            self._say(f"FAULT: {why}; servoing stopped")
            self._stop_servo()

    def _stop_servo(self) -> None:
        if self._servoing:
            self._servoing = False
            if not self.control.isConnected():
                return
            try:
                self.control.servoStop()
            except RuntimeError as exc:
                self._say(f"servoStop failed: {exc}")

    def _failed(self, call: str, exc: Exception) -> str:
        """Why ``call`` raised: most often the connection went down during it (ur-rtde then tries to reconnect)."""
        if not (self.receive.isConnected() and self.control.isConnected()):
            return f"lost connection to the controller {self.robot_ip} ({call}: {exc})"
        return f"{call} failed: {exc}"

    def _cause(self, fallback: str) -> str:
        """Why the controller refused: a refusal follows a safety stop or a stopped script, which its next state
        packages name more exactly (read for up to ``CAUSE_WAIT`` s); else ``fallback``."""
        deadline = time.monotonic() + CAUSE_WAIT
        while True:
            ts, _, _, why = self._read()
            if why or ts is None or time.monotonic() >= deadline:
                return why or fallback
            time.sleep(0.002)

    def _kick(self) -> None:
        """Keep the controller's watchdog fed on a tick without a new command (servoJ feeds it too)."""
        try:
            self.control.kickWatchdog()
        except RuntimeError as exc:
            self._latch(self._failed("kickWatchdog", exc))

    def _command(self, cmd: JointSample, q_measured: np.ndarray, last: JointSample | None) -> None:
        """Send ``cmd`` as one servoJ if it passes the simulator's command check (from ``last``, the previous one
        accepted, or for the first from where the arm is)."""
        prev, elapsed = (q_measured, 0.0) if last is None else (last.q, cmd.stamp - last.stamp)
        try:
            check_command(cmd.q, cmd.dq, self.platform.arm_joints, self.platform.limits, prev, elapsed, self.timeout)
        except TrajectoryError as exc:
            self.stats["refused"] += 1
            self._latch(f"command {exc}")
            return
        t, lookahead, gain = self.servo
        try:
            ok = self.control.servoJ(list(map(float, np.asarray(cmd.q))), 0.0, 0.0, t, lookahead, gain)
        except RuntimeError as exc:
            self._latch(self._failed("servoJ", exc))
            return
        if not ok:
            self._latch(self._cause("the controller refused servoJ (control script not ready)"))
            return
        self._servoing = True
        self.stats["servoj"] += 1

    def run(self) -> int:
        """Bridge until stopped; the exit status: 0 after a clean stop, 1 after a fault."""
        n = self.platform.n_arm
        last_ts, last_new, last_tick = None, time.monotonic(), time.monotonic()
        q = dq = None
        accepted, began = None, False
        self._say(f"ready: {self.link.where} <-> {self.robot_ip}")
        next_tick = time.monotonic()
        try:
            while not self.stop_event.is_set():
                now = time.monotonic()
                starved, last_tick = now - last_tick > self.timeout / 2, now
                ts, q_new, dq_new, why = self._read()
                lost = ts is None
                if not lost:
                    if ts != last_ts:
                        last_new, last_ts = now, ts
                        q, dq = np.array(q_new), np.array(dq_new)
                        fresh_state = True
                    else:
                        fresh_state = False
                        if now - last_new > self.timeout and not starved:  # ur-rtde's own deadline is 2.5 s
                            why, lost = f"no data from the controller for {(now - last_new) * 1e3:.0f} ms", True
                if why:
                    self._latch(why)
                if lost:
                    if q is not None:  # say so a few times (UDP may drop one), then go: nothing left to bridge
                        for _ in range(3):
                            self.link.publish(q, np.zeros(n), q, np.zeros(n), False, healthy=False, reason=self.fault)
                    return 1
                cmd = self.link.latest
                fresh = cmd is not None and now - cmd.stamp <= self.timeout
                if fresh_state:
                    moving = bool(fresh and self._servoing)
                    self.link.publish(q, dq, q, dq, moving, healthy=self.fault is None, reason=self.fault or "")
                    self.stats["status_sent"] += 1
                if fresh and self.fault is None and (accepted is None or cmd.stamp != accepted.stamp):
                    self._command(cmd, q, accepted)
                    accepted = cmd
                elif self.fault is None:
                    self._kick()
                if fresh:
                    began = True
                elif began and not starved:  # the driver stopped streaming: closed, or faulted
                    self._say("commands stopped" + (f" after the fault: {self.fault}" if self.fault else ""))
                    return 1 if self.fault else 0
                next_tick += self.period
                time.sleep(max(0.0, next_tick - time.monotonic()))
                if time.monotonic() - next_tick > 10 * self.period:
                    next_tick = time.monotonic()
            self._say("stopped by a signal")
            return 1 if self.fault else 0
        finally:
            self.close()

    def close(self) -> None:
        """servoStop, stopScript, disconnect: the arm is left stopped and the controller free."""
        self._stop_servo()
        steps = [self.control.disconnect, self.receive.disconnect]
        if self.control.isConnected():
            steps.insert(0, self.control.stopScript)
        for step in steps:
            try:
                step()
            except RuntimeError as exc:
                self._say(f"{step.__name__} failed: {exc}")
        self.link.close()
        self._say(f"closed: {self.stats}")


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--platform", required=True, help="a platform whose arm speaks the 'joint' LCM protocol")
    parser.add_argument("--robot-ip", required=True, help="the UR controller's address")
    parser.add_argument("--lcm-url", help="override the platform's LCM URL")
    parser.add_argument("--servo-time", type=float, default=SERVO_TIME, help="servoJ's t in s (default %(default)s)")
    parser.add_argument("--lookahead", type=float, default=LOOKAHEAD, help="servoJ's lookahead_time in s")
    parser.add_argument("--gain", type=float, default=GAIN, help="servoJ's proportional gain")
    parser.add_argument(
        "--watchdog-hz",
        type=float,
        default=WATCHDOG_HZ,
        help="the controller stops its control script when the bridge writes nothing for 1/this s",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    """``qdgrasp bridge ur-rtde``: connect, print 'ready' (stderr), bridge until stopped."""
    from qdgrasp.platforms import load_platform

    platform = load_platform(args.platform).with_endpoints(args.lcm_url)
    bridge = UrRtdeBridge(
        platform,
        args.robot_ip,
        servo_time=args.servo_time,
        lookahead=args.lookahead,
        gain=args.gain,
        watchdog_hz=args.watchdog_hz,
    )
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, bridge.stop_event.on_signal)
    return bridge.run()


def main(argv: list[str], prog: str = "python -m qdgrasp.platforms.bridges.ur_rtde") -> int:
    """The command line (``qdgrasp bridge ur-rtde`` passes its arguments here); the exit status."""
    args = add_arguments(argparse.ArgumentParser(prog=prog, description=__doc__.split("\n")[0])).parse_args(argv)
    try:
        return run(args)
    except QDGraspError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

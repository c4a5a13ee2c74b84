"""The robot driver interface every platform's ``driver.py`` class implements, with the safety checks built in.

Safety lives here, in the base class, so that no driver can forget it (LeRobot's lesson): trajectories are refused
(never clamped) outside the position, velocity and acceleration limits or when they start away from the measured
state; the measured state must be fresh (watchdog); a fault stops the motion and is raised to the caller.
Subclasses implement the ``_`` hooks: how to connect, where the latest state is, how to run a motion.
"""

from __future__ import annotations

import abc
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from qdgrasp.errors import DriverError, NotFoundError
from qdgrasp.platforms.trajectory import JointTrajectory, check_trajectory, streamed_from

if TYPE_CHECKING:
    from qdgrasp.platforms.platform import Platform


@dataclass
class RobotState:
    """What a driver measures: arm joint positions and velocities, actuated gripper joints, and health."""

    q: np.ndarray
    dq: np.ndarray
    gripper: dict[str, float] = field(default_factory=dict)
    stamp: float = 0.0  # time.monotonic() of reception (sim drivers: simulated time)
    healthy: bool = True
    message: str = ""


class Motion:
    """Handle on a running arm or gripper motion: progress, wait, cancel (py_trees-friendly: never blocks)."""

    def __init__(self, duration: float, cancel_hook=None):
        self.duration = duration
        self._done = threading.Event()
        self._error: BaseException | None = None
        self._cancelled = False
        self._progress = 0.0
        self._cancel_hook = cancel_hook

    @property
    def done(self) -> bool:
        return self._done.is_set()

    @property
    def cancelled(self) -> bool:
        return self._cancelled

    @property
    def error(self) -> BaseException | None:
        return self._error

    @property
    def progress(self) -> float:
        """Fraction of the trajectory's duration executed, 0..1."""
        return self._progress

    def wait(self, timeout: float | None = None) -> None:
        """Block until the motion ends; raise its DriverError if it failed."""
        if not self._done.wait(timeout):
            raise DriverError(f"motion still running after {timeout} s (progress {self._progress:.0%})")
        if self._error is not None:
            raise self._error

    def cancel(self) -> None:
        """Stop the motion where it is (the robot holds its current position)."""
        if not self.done:
            self._cancelled = True
            if self._cancel_hook is not None:
                self._cancel_hook()
            self._finish()

    # -- for drivers --------------------------------------------------------------------------------------------
    def _set_progress(self, value: float) -> None:
        self._progress = float(min(max(value, 0.0), 1.0))

    def _finish(self, error: BaseException | None = None) -> None:
        if not self._done.is_set():
            self._error = error
            if error is None and not self._cancelled:
                self._progress = 1.0
            self._done.set()


class Driver(abc.ABC):
    """Connects to one robot (arm + gripper) described by a ``Platform``."""

    #: how far (rad) the first trajectory sample may be from the measured position
    start_tolerance = 0.02

    def __init__(self, platform: Platform, **options):
        self.platform = platform
        self.options = options
        self._motion: Motion | None = None
        self._lock = threading.RLock()
        self.connected = False

    # -- lifecycle ----------------------------------------------------------------------------------------------
    def connect(self, timeout: float = 5.0) -> None:
        """Open the transports and wait for the first fresh state."""
        self._connect()
        self.connected = True
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.read_state()
                return
            except DriverError as exc:
                if time.monotonic() > deadline:
                    self.close()
                    raise DriverError(f"{self.platform.name}: no robot state within {timeout} s ({exc})") from None
                time.sleep(0.01)

    def close(self) -> None:
        """Stop any motion and release the transports (idempotent)."""
        if self._motion is not None and not self._motion.done:
            self._motion.cancel()
        if self.connected:
            self._close()
        self.connected = False

    def __enter__(self) -> Driver:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- state --------------------------------------------------------------------------------------------------
    @property
    def status_timeout(self) -> float:
        """Seconds without a state update before the driver reports a fault."""
        return float(self.options.get("status_timeout", 0.15))

    def read_state(self) -> RobotState:
        """The latest measured state; DriverError if it is missing, stale or unhealthy."""
        if not self.connected:
            raise DriverError(f"{self.platform.name}: driver is not connected")
        state = self._latest_state()
        if state is None:
            raise DriverError(f"{self.platform.name}: no state received yet")
        age = self._now() - state.stamp
        if age > self.status_timeout:
            raise DriverError(
                f"{self.platform.name}: robot state is {age * 1e3:.0f} ms old "
                f"(limit {self.status_timeout * 1e3:.0f} ms): connection lost?"
            )
        if not state.healthy:
            raise DriverError(f"{self.platform.name}: robot reports a fault: {state.message}")
        return state

    # -- motion -------------------------------------------------------------------------------------------------
    @property
    def command_period(self) -> float:
        """Seconds between arm commands: what ``check_trajectory`` bounds the streamed finite differences at."""
        return 1.0 / float(self.platform.config.driver.command_rate)

    def execute(self, traj: JointTrajectory, blocking: bool = True, timeout: float | None = None) -> Motion:
        """Run an arm trajectory after the safety checks; blocking waits (and raises on failure).

        The checks are exact on what is streamed (``check_trajectory``): ``traj`` itself, then, if the robot is being
        held elsewhere than its start (plans start from the measured state), ``traj`` behind a ramp from the held
        command (``streamed_from``); the motion's duration includes the ramp."""
        if self.moving:
            raise DriverError(f"{self.platform.name}: a motion is already running; cancel it first")
        # the checks run outside the lock (they are bounded, but a long trajectory takes a few hundred ms) ...
        state = self.read_state()
        names, limits, period = self.platform.arm_joints, self.platform.limits, self.command_period
        check_trajectory(traj, names, limits, state.q, self.start_tolerance, period)
        held = self._commanded()
        streamed = streamed_from(traj, state.q if held is None else held, limits, period)
        if streamed is not traj:
            check_trajectory(streamed, names, limits, period=period)
        with self._lock:  # ... and what they assumed is confirmed under it
            if self.moving:
                raise DriverError(f"{self.platform.name}: a motion is already running; cancel it first")
            now_held = self._commanded()
            if (held is None) != (now_held is None) or (held is not None and not np.array_equal(held, now_held)):
                raise DriverError(f"{self.platform.name}: the held command changed during the checks; plan again")
            self.read_state()
            self._motion = self._start_trajectory(streamed)
        if blocking:
            self._motion.wait(timeout if timeout is not None else streamed.duration + 5.0)
        return self._motion

    def command_gripper(
        self, synergy: str, closing: float = 1.0, blocking: bool = True, duration: float = 1.0
    ) -> Motion:
        """Move the gripper to ``synergy`` at ``closing`` (0 = pre-shape, 1 = closing target)."""
        if synergy not in self.platform.gripper.synergy_names:
            raise NotFoundError(
                f"unknown synergy '{synergy}'; {self.platform.name} has {self.platform.gripper.synergy_names}"
            )
        if not 0.0 <= closing <= 1.0:
            raise DriverError(f"closing must be within [0, 1]; found {closing}")
        self.read_state()
        posture = self.platform.gripper.posture(synergy, closing)
        actuated = {j: posture[j] for j in self.platform.gripper.actuated}
        motion = self._start_gripper(actuated, duration)
        if blocking:
            motion.wait(duration + 5.0)
        return motion

    @property
    def moving(self) -> bool:
        """Whether an arm trajectory is being executed."""
        return self._motion is not None and not self._motion.done

    def stop(self) -> None:
        """Cancel the running motion; the robot holds where it is."""
        if self._motion is not None:
            self._motion.cancel()

    # -- hooks --------------------------------------------------------------------------------------------------
    @abc.abstractmethod
    def _connect(self) -> None: ...

    @abc.abstractmethod
    def _close(self) -> None: ...

    @abc.abstractmethod
    def _latest_state(self) -> RobotState | None: ...

    @abc.abstractmethod
    def _start_trajectory(self, traj: JointTrajectory) -> Motion: ...

    @abc.abstractmethod
    def _start_gripper(self, targets: dict[str, float], duration: float) -> Motion: ...

    def _commanded(self) -> np.ndarray | None:
        """The position the robot is commanded to hold now (a new motion ramps from there); None: the measured one."""
        return None

    def _now(self) -> float:
        """The clock that ``RobotState.stamp`` uses."""
        return time.monotonic()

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
from qdgrasp.platforms.trajectory import (
    MAX_WAYPOINTS,
    JointTrajectory,
    SplicePoint,
    TrajectoryError,
    check_splice,
    check_trajectory,
    spliced,
    streamed_from,
)

__all__ = ["Driver", "Motion", "RobotState", "SplicePoint", "SpliceRefused"]

if TYPE_CHECKING:
    from qdgrasp.platforms.platform import Platform

STALL_S = 5.0  # s a blocking wait lets a motion's progress stand still before it fails (its driver is stuck)


@dataclass
class RobotState:
    """What a driver measures: arm joint positions and velocities, actuated gripper joints, and health."""

    q: np.ndarray
    dq: np.ndarray
    gripper: dict[str, float] = field(default_factory=dict)
    stamp: float = 0.0  # time.monotonic() of reception (sim drivers: simulated time)
    healthy: bool = True
    message: str = ""


class SpliceRefused(DriverError):
    """A splice was refused; the running motion goes on untouched (not a fault of the robot)."""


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
    #: how far a continuation's start may be from its splice point (rad, rad/s): rounding, not a step
    splice_tolerance = 1e-6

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
            self._wait(self._motion, timeout)
        return self._motion

    @staticmethod
    def _wait(motion: Motion, timeout: float | None) -> None:
        """Wait for ``motion``: ``timeout`` s, or (None) for as long as it progresses. A simulated robot on a busy
        machine runs slower than the wall clock, so a bound in wall time would trip without a fault; a motion
        whose progress stands still for ``STALL_S`` (its driver's thread stuck) fails."""
        if timeout is not None:
            motion.wait(timeout)
            return
        last, since = motion.progress, time.monotonic()
        while not motion._done.wait(0.05):
            if motion.progress > last:
                last, since = motion.progress, time.monotonic()
            elif time.monotonic() - since > STALL_S:
                raise DriverError(f"motion made no progress for {STALL_S:g} s (progress {motion.progress:.0%})")
        motion.wait(0.0)

    def splice_point(self, lead: float) -> SplicePoint:
        """The running motion's commanded state ``lead`` s ahead of now (on the motion's clock): where a continuation
        for ``splice`` starts. DriverError if no arm motion is running or it ends before then."""
        if not (np.isfinite(lead) and lead >= 0):
            raise DriverError(f"splice lead must be finite and >= 0 s; found {lead}")
        running = self._running()
        if running is None:
            raise DriverError(f"{self.platform.name}: no arm motion is running: nothing to splice into")
        _, traj, now = running
        at = now + float(lead)
        if at >= traj.duration:
            raise DriverError(
                f"{self.platform.name}: the running motion ends at t={traj.duration:.4f} s, before the splice point "
                f"t={at:.4f} s (now {now:.4f} s + lead {lead} s)"
            )
        q, dq = traj.sample(at)
        return SplicePoint(at, q, dq, traj.acceleration(at))

    def splice(self, point: SplicePoint, continuation: JointTrajectory) -> Motion:
        """Replace everything the running motion streams after ``point.t`` with ``continuation`` (its t = 0 at
        ``point.t``), without a stop; the same ``Motion`` handle goes on (its duration changes).

        Refused with ``SpliceRefused`` (the running motion untouched) unless: a motion is running and ``point`` lies
        on its curve (taken from it, not spliced away since); ``continuation`` starts at ``point.q`` / ``point.dq``
        within ``splice_tolerance``; the spliced curve passes ``check_splice`` (``check_trajectory`` on the window
        around the splice and the whole continuation, with its end hold); and, when the swap happens, ``point.t`` is
        still at least one command period ahead (nothing already streamed changes)."""
        names, limits, period = self.platform.arm_joints, self.platform.limits, self.command_period
        refuse = f"{self.platform.name}: splice refused"
        if not isinstance(continuation, JointTrajectory) or continuation.n != len(names):
            raise SpliceRefused(f"{refuse}: the continuation must be a JointTrajectory of the {len(names)} arm joints")
        if len(continuation.t) > MAX_WAYPOINTS:
            raise SpliceRefused(f"{refuse}: continuation of {len(continuation.t)} waypoints; at most {MAX_WAYPOINTS}")
        q_p, dq_p = np.asarray(point.q, float), np.asarray(point.dq, float)
        if not (np.isfinite(point.t) and q_p.shape == dq_p.shape == (len(names),) and np.isfinite([q_p, dq_p]).all()):
            raise SpliceRefused(f"{refuse}: splice point must be finite with {len(names)} joints; found {point}")
        if continuation.dq is None:
            raise SpliceRefused(f"{refuse}: the continuation has no dq (splicing needs Hermite trajectories)")
        for what, have, want in (("position", continuation.q[0], q_p), ("velocity", continuation.dq[0], dq_p)):
            gap = np.abs(have - want)
            j = int(np.argmax(np.where(np.isfinite(gap), gap, np.inf)))
            if not gap[j] <= self.splice_tolerance:
                raise SpliceRefused(
                    f"{refuse}: the continuation starts {gap[j]:.6f} from the splice point's {what} of joint "
                    f"'{names[j]}' (tolerance {self.splice_tolerance})"
                )
        with self._lock:  # one splice at a time; the swap itself is atomic with the streaming (``_swap``)
            running = self._running()
            if running is None:
                raise SpliceRefused(f"{refuse}: no arm motion is running")
            motion, traj, now = running
            if point.t < now + period:
                raise SpliceRefused(
                    f"{refuse}: the splice point t={point.t:.4f} s is less than a command period ({period} s) ahead of "
                    f"now (t={now:.4f} s)"
                )
            if point.t >= traj.duration:
                raise SpliceRefused(f"{refuse}: the motion ends at t={traj.duration:.4f} s, before {point.t:.4f} s")
            q, dq = traj.sample(point.t)
            if not (np.allclose(q, q_p, rtol=0, atol=1e-9) and np.allclose(dq, dq_p, rtol=0, atol=1e-9)):
                raise SpliceRefused(
                    f"{refuse}: the splice point is not on the running motion's curve at t={point.t:.4f} s "
                    "(taken from another motion, or spliced away since)"
                )
            try:
                combined = spliced(traj, point.t, continuation)
                check_splice(combined, point.t, names, limits, period)
            except TrajectoryError as exc:
                raise SpliceRefused(f"{refuse}: {exc}") from exc
            why = self._swap(motion, traj, combined, point.t)
            if why:
                raise SpliceRefused(f"{refuse}: {why}")
        return motion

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
            self._wait(motion, None)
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

    def _running(self) -> tuple[Motion, JointTrajectory, float] | None:
        """The running arm motion, the trajectory being streamed (ramp included) and the time on its clock of the
        next command; None when no arm trajectory is being streamed. Drivers that can splice implement it."""
        return None

    def _swap(self, motion: Motion, old: JointTrajectory, new: JointTrajectory, at: float) -> str:
        """Atomically with the streaming: stream ``new`` instead of ``old`` if ``motion`` still streams ``old`` and
        its next command is at least one command period before ``at``; else say why not (nothing changed)."""
        return "this driver cannot splice"

    def _commanded(self) -> np.ndarray | None:
        """The position the robot is commanded to hold now (a new motion ramps from there); None: the measured one."""
        return None

    def _now(self) -> float:
        """The clock that ``RobotState.stamp`` uses."""
        return time.monotonic()

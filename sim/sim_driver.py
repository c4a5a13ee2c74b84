"""The simulation driver: the platform's Driver interface executed in a pybullet ``World``.

Motions step the physics in a worker thread (as fast as the CPU allows, or in real time), so ``execute`` can be
blocking or asynchronous with progress and cancel, exactly like a real driver. Its clock is simulated time.
``execute`` is the base class's: the same exact limit check as the real drivers, and the ramp from the held target;
the trajectory is sampled at every physics step (1/240 s, within ``trajectory.JITTER`` of a 250 Hz command period).
The arm and the gripper move at once, as on a real robot: one worker steps the world while either has a motion,
and ``splice`` swaps the arm's trajectory between two steps.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from qdgrasp.errors import DriverError
from qdgrasp.platforms.driver import Driver, Motion, RobotState
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.sim.world import TIME_STEP, World

SETTLE_S = 0.25  # extra simulated time after a trajectory for the controllers to settle


@dataclass
class _ArmRun:
    traj: JointTrajectory
    motion: Motion
    k: int = 0  # the next physics step: its command is traj.sample(k * TIME_STEP)


@dataclass
class _GripperRun:
    motion: Motion
    steps: int
    k: int = 0


class SimDriver(Driver):
    def __init__(self, platform, world: World | None = None, realtime: bool = False, **options):
        super().__init__(platform, **options)
        self.world = world
        self._owns_world = world is None
        self.realtime = realtime
        self._sim_lock = threading.Lock()  # the runs and the worker's existence; the worker commands under it
        self._arm: _ArmRun | None = None
        self._gripper: _GripperRun | None = None
        self._worker: threading.Thread | None = None
        self._hold = None

    def _connect(self) -> None:
        if self.world is None:
            self.world = World(self.platform)
        self._hold, _ = self.world.arm_state()

    def _close(self) -> None:
        with self._sim_lock:
            for run in (self._arm, self._gripper):
                if run is not None:
                    run.motion._finish(DriverError(f"{self.platform.name}: the driver was closed during the motion"))
            self._arm = self._gripper = None
            worker = self._worker
        if worker is not None:
            worker.join()
        if self._owns_world and self.world is not None:
            self.world.close()
            self.world = None

    def _now(self) -> float:
        return self.world.time

    def _commanded(self) -> np.ndarray | None:
        return None if self._hold is None else np.array(self._hold, float)

    def _latest_state(self) -> RobotState:
        q, dq = self.world.arm_state()
        return RobotState(q, dq, self.world.gripper_state(), stamp=self.world.time)

    # -- the worker ---------------------------------------------------------------------------------------------
    def _run(self) -> None:
        """Step the world while an arm or gripper motion runs; each step's commands are set under the lock."""
        t_wall, k = time.monotonic(), 0
        while True:
            with self._sim_lock:
                if self._arm is None and self._gripper is None:
                    self._worker = None
                    return
                try:
                    self._command_step()
                except Exception as exc:  # pybullet errors, a closed world: surface them on the motions
                    self._fail(exc)
                    self._worker = None
                    return
            try:
                self.world.step()
            except Exception as exc:
                with self._sim_lock:
                    self._fail(exc)
                    self._worker = None
                return
            k += 1
            if self.realtime:
                time.sleep(max(0.0, t_wall + k * TIME_STEP - time.monotonic()))

    def _command_step(self) -> None:
        arm, gripper = self._arm, self._gripper
        if arm is not None:
            t = arm.k * TIME_STEP
            if t >= arm.traj.duration + SETTLE_S:
                self._arm = None
                arm.motion._finish()
            else:
                q, dq = arm.traj.sample(t)
                self.world.command_arm(q, dq if t < arm.traj.duration else None)
                arm.k += 1
                arm.motion._set_progress(t / arm.traj.duration)
        if self._arm is None and self._hold is not None:
            self.world.command_arm(self._hold)
        if gripper is not None:
            gripper.k += 1
            gripper.motion._set_progress(gripper.k / gripper.steps)
            if gripper.k >= gripper.steps:
                self._gripper = None
                gripper.motion._finish()

    def _fail(self, exc: Exception) -> None:
        for run in (self._arm, self._gripper):
            if run is not None:
                run.motion._finish(DriverError(f"simulation failed during the motion: {exc}"))
        self._arm = self._gripper = None

    def _ensure_worker(self) -> None:
        """Under the lock: start the worker unless it runs (it clears ``_worker`` under the lock when it ends)."""
        if self._worker is None:
            self._worker = threading.Thread(target=self._run, name=f"{self.platform.name}-sim", daemon=True)
            self._worker.start()

    # -- hooks --------------------------------------------------------------------------------------------------
    def _start_trajectory(self, traj: JointTrajectory) -> Motion:
        motion = Motion(traj.duration)
        motion._cancel_hook = lambda: self._cancel_arm(motion)
        with self._sim_lock:
            self._hold = traj.q[-1]
            self._arm = _ArmRun(traj, motion)
            self._ensure_worker()
        return motion

    def _cancel_arm(self, motion: Motion) -> None:
        with self._sim_lock:
            if self._arm is not None and self._arm.motion is motion:
                self._arm = None
                self._hold, _ = self.world.arm_state()  # hold where the arm is
                self.world.command_arm(self._hold)

    def _running(self) -> tuple[Motion, JointTrajectory, float] | None:
        with self._sim_lock:
            arm = self._arm
            return None if arm is None else (arm.motion, arm.traj, arm.k * TIME_STEP)

    def _swap(self, motion: Motion, old: JointTrajectory, new: JointTrajectory, at: float) -> str:
        with self._sim_lock:  # the worker commands under this lock: no step sees half a swap
            arm = self._arm
            if arm is None or arm.motion is not motion or arm.traj is not old or motion.done:
                return "the motion ended, was stopped or was spliced during the checks"
            now = arm.k * TIME_STEP
            if at < now + self.command_period:
                return f"the splice point t={at:.4f} s is less than a command period ahead now (t={now:.4f} s)"
            arm.traj, self._hold = new, new.q[-1]
            motion.duration = new.duration
        return ""

    def _start_gripper(self, targets: dict[str, float], duration: float) -> Motion:
        motion = Motion(duration)
        motion._cancel_hook = lambda: self._cancel_gripper(motion)
        with self._sim_lock:
            self.world.command_gripper(targets)
            if self._gripper is not None:
                self._gripper.motion._cancelled = True  # superseded: it ends where the new one starts
                self._gripper.motion._finish()
            self._gripper = _GripperRun(motion, max(1, math.ceil(duration / TIME_STEP)))
            self._ensure_worker()
        return motion

    def _cancel_gripper(self, motion: Motion) -> None:
        with self._sim_lock:
            if self._gripper is not None and self._gripper.motion is motion:
                self._gripper = None
                self.world.command_gripper(self.world.gripper_state())  # hold the fingers where they are

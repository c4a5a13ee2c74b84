"""The simulation driver: the platform's Driver interface executed in a pybullet ``World``.

Motions step the physics in a worker thread (as fast as the CPU allows, or in real time), so ``execute`` can be
blocking or asynchronous with progress and cancel, exactly like a real driver. Its clock is simulated time.
``execute`` is the base class's: the same exact limit check as the real drivers, and the ramp from the held target;
the trajectory is sampled at every physics step (1/240 s, within ``trajectory.JITTER`` of a 250 Hz command period).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from qdgrasp.errors import DriverError
from qdgrasp.platforms.driver import Driver, Motion, RobotState
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.sim.world import TIME_STEP, World

SETTLE_S = 0.25  # extra simulated time after a trajectory for the controllers to settle


class SimDriver(Driver):
    def __init__(self, platform, world: World | None = None, realtime: bool = False, **options):
        super().__init__(platform, **options)
        self.world = world
        self._owns_world = world is None
        self.realtime = realtime
        self._cancel = threading.Event()
        self._worker: threading.Thread | None = None
        self._hold = None

    def _connect(self) -> None:
        if self.world is None:
            self.world = World(self.platform)
        self._hold, _ = self.world.arm_state()

    def _close(self) -> None:
        self._join()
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

    def _join(self) -> None:
        if self._worker is not None:
            self._cancel.set()
            self._worker.join()
            self._worker = None
        self._cancel.clear()

    def _run(self, motion: Motion, duration: float, per_step) -> None:
        """Step the world for ``duration`` s of simulated time, calling ``per_step(t)`` before each step."""
        steps = max(1, int(np.ceil(duration / TIME_STEP)))
        t_wall = time.monotonic()
        try:
            for k in range(steps):
                if self._cancel.is_set():
                    q, _ = self.world.arm_state()
                    self._hold = q
                    self.world.command_arm(q)
                    return
                per_step(k * TIME_STEP)
                self.world.step()
                motion._set_progress((k + 1) / steps)
                if self.realtime:
                    time.sleep(max(0.0, t_wall + (k + 1) * TIME_STEP - time.monotonic()))
            motion._finish()
        except Exception as exc:  # pybullet errors, a closed world: surface them on the motion
            motion._finish(DriverError(f"simulation failed during the motion: {exc}"))

    def _start(self, duration: float, per_step) -> Motion:
        self._join()
        motion = Motion(duration, cancel_hook=self._cancel.set)
        self._worker = threading.Thread(target=self._run, args=(motion, duration, per_step), daemon=True)
        self._worker.start()
        return motion

    def _start_trajectory(self, traj: JointTrajectory) -> Motion:
        def per_step(t: float) -> None:
            q, dq = traj.sample(t)
            self.world.command_arm(q, dq if t < traj.duration else None)

        self._hold = traj.q[-1]
        return self._start(traj.duration + SETTLE_S, per_step)

    def _start_gripper(self, targets: dict[str, float], duration: float) -> Motion:
        self.world.command_gripper(targets)
        hold = self._hold

        def per_step(_t: float) -> None:
            if hold is not None:
                self.world.command_arm(hold)

        return self._start(duration, per_step)

"""A driver assembled from the platform's transports: the arm and hand links named in ``driver.transports``.

A streaming thread sends arm targets at ``driver.command_rate`` while connected: the active trajectory's samples,
or a hold at the last target. It watches the status stream: when the state goes stale or reports a fault, the
running motion fails with a DriverError and streaming stops (so the robot's own watchdog stops the arm); when
fresh status returns (a restarted bridge), the hold target re-synchronises to the measured position.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from qdgrasp.errors import DriverError
from qdgrasp.platforms.driver import Driver, Motion, RobotState
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.platforms.transports.links import open_link

SETTLE_S = 0.2  # keep streaming the final target this long after a trajectory's end
HAND_PERIOD_S = 0.02


class TransportDriver(Driver):
    def _connect(self) -> None:
        transports = self.platform.config.driver.transports
        if "arm" not in transports:
            raise DriverError(f"{self.platform.name}: driver.transports has no 'arm' endpoint")
        g = self.platform.gripper
        lim = self.platform.description.joint_limits
        self.arm = open_link(transports["arm"], self.platform.n_arm)
        self.hand = None
        if "hand" in transports:
            lower = [lim[j][0] for j in g.actuated]
            upper = [lim[j][1] for j in g.actuated]
            self.hand = open_link(transports["hand"], len(g.actuated), lower, upper)
        self._hold: np.ndarray | None = None
        self._traj: tuple[JointTrajectory, float, Motion] | None = None
        self._hand_target: np.ndarray | None = None
        self._hand_motion: tuple[Motion, float] | None = None
        self._stop_stream = threading.Event()
        self._stream_lock = threading.Lock()
        self._streamer = threading.Thread(target=self._stream, name=f"{self.platform.name}-stream", daemon=True)
        self._streamer.start()

    def _close(self) -> None:
        self._stop_stream.set()
        self._streamer.join(timeout=1.0)
        self.arm.close()
        if self.hand is not None:
            self.hand.close()

    @property
    def status_timeout(self) -> float:
        return float(self.options.get("status_timeout", self.platform.config.driver.transports["arm"].status_timeout))

    @property
    def hand_timeout(self) -> float:
        """Seconds without hand status before the hand counts as lost (its own transport's setting)."""
        hand = self.platform.config.driver.transports.get("hand")
        return float(hand.status_timeout) if hand is not None else self.status_timeout

    @property
    def rejected(self) -> dict[str, int]:
        """Messages and frames the links refused (foreign, malformed), by channel or CAN id."""
        out = dict(self.arm.rejected)
        if self.hand is not None:
            out.update(self.hand.rejected)
        return out

    def _latest_state(self) -> RobotState | None:
        a = self.arm.latest
        if a is None:
            return None
        state = RobotState(a.q, a.dq, stamp=a.stamp, healthy=a.healthy, message=a.message)
        if self.hand is not None:
            h = self.hand.latest
            if h is None or time.monotonic() - h.stamp > self.hand_timeout:
                state.healthy, state.message = False, "hand status missing or stale"
            else:
                state.gripper = dict(zip(self.platform.gripper.actuated, h.q, strict=True))
                if not h.healthy:
                    state.healthy, state.message = False, h.message
        return state

    def _fresh(self, now: float, starved: bool) -> tuple[bool, str]:
        a = self.arm.latest
        if starved and a is not None:
            return a.healthy, a.message
        if a is None or now - a.stamp > self.status_timeout:
            age = "none" if a is None else f"{(now - a.stamp) * 1e3:.0f} ms old"
            return False, f"arm status lost ({age}, limit {self.status_timeout * 1e3:.0f} ms)"
        if not a.healthy:
            return False, a.message
        return True, ""

    def _stream(self) -> None:
        period = 1.0 / self.platform.config.driver.command_rate
        next_tick = self._last_check = time.monotonic()
        self._last_hand = 0.0
        while not self._stop_stream.is_set():
            try:
                self._tick(time.monotonic())
            except Exception as exc:  # a transport error must fail the motion, not kill streaming silently
                with self._stream_lock:
                    for motion in [
                        m for m in (self._traj and self._traj[2], self._hand_motion and self._hand_motion[0]) if m
                    ]:
                        motion._finish(DriverError(f"{self.platform.name}: streaming failed: {exc!r}"))
                    self._traj, self._hand_motion, self._hold = None, None, None
            next_tick += period
            time.sleep(max(0.0, next_tick - time.monotonic()))
            if time.monotonic() - next_tick > 10 * period:
                next_tick = time.monotonic()  # fell behind (suspended process): do not burst

    def _tick(self, now: float) -> None:
        # After a gap in this process's own scheduling (loaded machine, swap), status that arrived meanwhile is
        # still queued for the receive threads: ages say nothing about the robot yet, so judge them next tick.
        starved, self._last_check = now - self._last_check > self.status_timeout / 2, now
        with self._stream_lock:
            self._tick_arm(now, starved)
            if self.hand is not None:
                self._tick_hand(now, starved)

    def _tick_arm(self, now: float, starved: bool) -> None:
        fresh, why = self._fresh(now, starved)
        if self._traj is not None:
            traj, t0, motion = self._traj
            if not fresh:
                self._traj, self._hold = None, None
                motion._finish(DriverError(f"{self.platform.name}: motion aborted: {why}"))
                return
            t = now - t0
            q, dq = traj.sample(t)
            self.arm.send(q, dq if t < traj.duration else np.zeros_like(dq))
            motion._set_progress(t / traj.duration)
            if t >= traj.duration + SETTLE_S:
                self._traj, self._hold = None, traj.q[-1].copy()
                motion._finish()
        elif fresh:
            if self._hold is None:
                self._hold = self.arm.latest.q.copy()  # (re)connected: hold where the robot is
            self.arm.send(self._hold, np.zeros(self.platform.n_arm))
        else:
            self._hold = None  # never replay an old target into a restarted robot

    def _tick_hand(self, now: float, starved: bool) -> None:
        if self._hand_target is not None and now - self._last_hand >= HAND_PERIOD_S:
            self.hand.send(self._hand_target, np.zeros_like(self._hand_target))
            self._last_hand = now
        if self._hand_motion is None:
            return
        motion, t_end = self._hand_motion
        h = self.hand.latest
        if h is None or (not starved and now - h.stamp > self.hand_timeout):
            self._hand_motion = None
            motion._finish(DriverError(f"{self.platform.name}: gripper motion aborted: hand status lost"))
        elif now >= t_end:
            self._hand_motion = None
            motion._finish()
        else:
            motion._set_progress(1.0 - (t_end - now) / motion.duration)

    def _commanded(self) -> np.ndarray | None:
        with self._stream_lock:
            if self._hold is None and self.arm.latest is not None:
                self._hold = self.arm.latest.q.copy()  # what the next tick would hold: fixed now, ramped from
            return None if self._hold is None else self._hold.copy()

    def _start_trajectory(self, traj: JointTrajectory) -> Motion:
        motion = Motion(traj.duration, cancel_hook=self._cancel_trajectory)
        with self._stream_lock:
            self._traj = (traj, time.monotonic(), motion)
        return motion

    def _cancel_trajectory(self) -> None:
        with self._stream_lock:
            self._traj = None
            latest = self.arm.latest
            self._hold = None if latest is None else latest.q.copy()

    def _start_gripper(self, targets: dict[str, float], duration: float) -> Motion:
        if self.hand is None:
            raise DriverError(f"{self.platform.name}: driver.transports has no 'hand' endpoint")
        motion = Motion(duration, cancel_hook=self._cancel_gripper)
        with self._stream_lock:
            self._hand_target = np.array([targets[j] for j in self.platform.gripper.actuated])
            self._hand_motion = (motion, time.monotonic() + duration)
        return motion

    def _cancel_gripper(self) -> None:
        with self._stream_lock:
            self._hand_motion = None
            latest = self.hand.latest
            self._hand_target = None if latest is None else latest.q.copy()

"""A driver assembled from the platform's transports: the arm and hand links named in ``driver.transports``.

A streaming thread sends arm targets at ``driver.command_rate`` while connected: the active trajectory's samples,
or a hold at the last target. Every tick it asks each transport what is wrong with it (``trouble``: status stale,
a fault the robot reports, a SIH heartbeat saying STOPPED, a second source on the status channel). On any trouble
on any transport the running arm and gripper motions fail with a DriverError naming the transport, and streaming
stops: the arm's own watchdog then stops it. Stopping, not holding, because the measured state may be false (a
second publisher): a hold would command whatever it says. A second source is latched until reconnect.

A splice (``Driver.splice``) swaps the trajectory being streamed under the streaming lock, only while its splice
point is at least one command period ahead of the motion's clock: no command already sent changes.

When a transport's robot side comes back after silence (its ``epoch`` changes: a restarted bridge), nothing old is
replayed: the arm holds where it is measured and the hand gets no target until a new command.

A command stream that paused (this process not scheduled) beyond ``COMMAND_TIMEOUT`` resumes the trajectory where
it paused: the robot side has held the arm, and the sample for *now* would be a jump from where it stopped (a
reflex, a latched fault). The motion's clock pauses with the stream (``pauses`` counts it); a shorter pause is a
step the robot accepts.

Real-time: the streaming thread and the links' receive threads run under SCHED_FIFO when ``driver.realtime``
allows (qdgrasp/realtime.py): the links are opened and the stream started inside ``realtime.inherited``, so every
thread they start, LCM's own C receive thread included, inherits the policy; ``realtime_refused`` says why not.

Scheduling: after a gap in this process's own scheduling (``starved``: a tick later than half the status timeout),
statuses that arrived meanwhile are still queued for the receive threads, so ages say nothing about the robot yet:
they are judged on the next tick. A dead robot stays silent on the next tick too; a starved driver does not.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from qdgrasp import realtime
from qdgrasp.errors import DriverError
from qdgrasp.platforms.driver import Driver, Motion, RobotState
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.platforms.transports.links import COMMAND_TIMEOUT, open_link

SETTLE_S = 0.2  # keep streaming the final target this long after a trajectory's end
HAND_PERIOD_S = 0.02


class TransportDriver(Driver):
    def _connect(self) -> None:
        transports = self.platform.config.driver.transports
        if "arm" not in transports:
            raise DriverError(f"{self.platform.name}: driver.transports has no 'arm' endpoint")
        self._epochs = {"arm": 0, "hand": 0}
        self._hold: np.ndarray | None = None
        self._traj: tuple[JointTrajectory, float, Motion] | None = None
        self._hand_target: np.ndarray | None = None
        self._hand_motion: tuple[Motion, float] | None = None
        self.pauses = 0  # trajectories resumed after the stream paused beyond the robot's watchdog
        self._last_arm_send: float | None = None  # the running trajectory's last sample sent (COMMAND_TIMEOUT)
        self._stop_stream = threading.Event()
        self._stream_lock = threading.Lock()
        with realtime.inherited(self.platform.config.driver.realtime, self.platform.name) as refused:
            self._open_links()
            self._last_check = time.monotonic()  # the streaming thread's last tick (see _starved)
            self._streamer = threading.Thread(target=self._stream, name=f"{self.platform.name}-stream", daemon=True)
            self._streamer.start()
        #: '' when the stream and the links' receive threads run under SCHED_FIFO, else why not (driver.realtime)
        self.realtime_refused = refused

    def _open_links(self) -> None:
        transports = self.platform.config.driver.transports
        g = self.platform.gripper
        lim = self.platform.description.joint_limits
        self.arm = open_link(transports["arm"], self.platform.n_arm, v_max=self.platform.limits.velocity)
        self.hand = None
        if "hand" in transports:
            lower = [lim[j][0] for j in g.actuated]
            upper = [lim[j][1] for j in g.actuated]
            try:  # no jump bound on the hand: simulated fingers snap faster than their URDF velocity (24 rad/s)
                self.hand = open_link(transports["hand"], len(g.actuated), lower, upper)
            except Exception:
                self.arm.close()
                raise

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
        now = time.monotonic()
        state = RobotState(a.q, a.dq, stamp=now - self.arm.silence(now))  # a receive backlog is no silence
        why = self._trouble(now, self._starved(now), arm_age=False)
        if why:  # a fault judged now: stamped now, so that read_state reports it rather than the age
            state.healthy, state.message, state.stamp = False, why, now
        if self.hand is not None and self.hand.latest is not None:
            state.gripper = dict(zip(self.platform.gripper.actuated, self.hand.latest.q, strict=True))
        return state

    def _trouble(self, now: float, starved: bool, arm_age: bool = True) -> str:
        """What is wrong with any transport, named ('arm: ...', 'hand: ...'); '' when all are fine. ``arm_age``
        False: the arm's age is left to the caller (read_state reports it in its own words)."""
        why = self.arm.trouble(now, self.status_timeout if arm_age else float("inf"), starved)
        if why:
            return f"arm: {why}"
        if self.hand is not None:
            why = self.hand.trouble(now, self.hand_timeout, starved)
            if why:
                return f"hand: {why}"
        return ""

    def _starved(self, now: float) -> bool:
        """Whether this process was not scheduled lately: the streaming thread's last tick is older than half the
        status timeout (it ticks every few ms). Statuses may then sit unread in the sockets: ages prove nothing."""
        return now - self._last_check > self.status_timeout / 2

    def _restarted(self, name: str, link) -> bool:
        """Whether ``link``'s robot side came back after silence since the last tick (a new source latched)."""
        changed = link.epoch != self._epochs[name]
        self._epochs[name] = link.epoch
        return changed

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
        starved, self._last_check = self._starved(now), now
        with self._stream_lock:
            why = self._trouble(now, starved)
            if self._restarted("arm", self.arm):
                self._hold = None  # never replay an old target into a restarted robot
                if self._traj is not None and not why:
                    why = f"arm: status came back after a silence (robot side restarted?): {self.arm.came_back}"
            if self.hand is not None and self._restarted("hand", self.hand):
                self._hand_target = None
                if self._hand_motion is not None and not why:
                    why = f"hand: status came back after a silence (robot side restarted?): {self.hand.came_back}"
            self._tick_arm(now, why)
            if self.hand is not None:
                self._tick_hand(now, why)

    def _tick_arm(self, now: float, why: str) -> None:
        gap = None if self._last_arm_send is None else now - self._last_arm_send
        if self._traj is not None:
            traj, t0, motion = self._traj
            if not why and gap is not None and gap > COMMAND_TIMEOUT:  # the arm was held: go on from there
                t0 += gap - self.command_period
                self._traj = (traj, t0, motion)
                self.pauses += 1
            if why:
                self._traj, self._hold = None, None
                motion._finish(DriverError(f"{self.platform.name}: motion aborted: {why}"))
                return
            t = now - t0
            q, dq = traj.sample(t)
            self.arm.send(q, dq if t < traj.duration else np.zeros_like(dq))
            self._last_arm_send = now
            motion._set_progress(t / traj.duration)
            if t >= traj.duration + SETTLE_S:
                self._traj, self._hold = None, traj.q[-1].copy()
                motion._finish()
        elif not why:
            if self._hold is None:
                self._hold = self.arm.latest.q.copy()  # (re)connected: hold where the robot is
            self.arm.send(self._hold, np.zeros(self.platform.n_arm))
        else:
            self._hold = None  # stop streaming: the robot's watchdog stops the arm; and never replay this target

    def _tick_hand(self, now: float, why: str) -> None:
        if why:
            self._hand_target = None  # a hand back from a fault or a restart gets no old target
        elif self._hand_target is not None and now - self._last_hand >= HAND_PERIOD_S:
            self.hand.send(self._hand_target, np.zeros_like(self._hand_target))
            self._last_hand = now
        if self._hand_motion is None:
            return
        motion, t_end = self._hand_motion
        if why:
            self._hand_motion = None
            motion._finish(DriverError(f"{self.platform.name}: gripper motion aborted: {why}"))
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
            self._epochs["arm"] = self.arm.epoch  # planned from this robot's state: a later restart fails it
            self._traj = (traj, time.monotonic(), motion)
            self._last_arm_send = None  # its first sample is where the arm is: a pause before it is no jump
        return motion

    def _running(self) -> tuple[Motion, JointTrajectory, float] | None:
        with self._stream_lock:
            if self._traj is None or self._traj[2].done:
                return None
            traj, t0, motion = self._traj
            return motion, traj, time.monotonic() - t0

    def _swap(self, motion: Motion, old: JointTrajectory, new: JointTrajectory, at: float) -> str:
        with self._stream_lock:  # the streaming thread samples under this lock: no tick sees half a swap
            if self._traj is None or self._traj[0] is not old or self._traj[2] is not motion or motion.done:
                return "the motion ended, was stopped or was spliced during the checks"
            now = time.monotonic() - self._traj[1]
            if at < now + self.command_period:
                return f"the splice point t={at:.4f} s is less than a command period ahead now (t={now:.4f} s)"
            self._traj = (new, self._traj[1], motion)
            motion.duration = new.duration
        return ""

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
            self._epochs["hand"] = self.hand.epoch
            self._hand_target = np.array([targets[j] for j in self.platform.gripper.actuated])
            self._hand_motion = (motion, time.monotonic() + duration)
        return motion

    def _cancel_gripper(self) -> None:
        with self._stream_lock:
            self._hand_motion = None
            latest = self.hand.latest
            self._hand_target = None if latest is None else latest.q.copy()

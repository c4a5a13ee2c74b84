"""One robot per status stream: the driver plans from the state it receives, so it must come from one robot.

UDP multicast and CAN carry no sender identity that python can see, so the stream itself is checked against what
one robot can produce. Each status carries the robot's clock (``robot_utime`` of drake's status, ``utime`` of the
joint status, the kernel's receive stamp of a CAN frame), and between two consecutive statuses:

- the clock must advance (two robots' clocks interleave: one of them goes backward);
- no joint may move more than ``2 * v_max * (dt + jitter) + tol`` (two robots in different states: a jump);
- over any ``window`` of the robot's clock there are at most ``1.6 x`` the protocol's nominal rate of statuses
  (two robots with the same clock and the same state: twice the rate).

A violation is latched as the link's ``fault`` until the driver reconnects: it cannot tell which of the two is the
robot, so it stops (see transport_driver). A restart ends the source: after a silence, a clock that began again, or a
silence longer than ``RESTART_SILENCE`` on both clocks; the next status latches a new one and increments ``epoch``:
the driver then replays no old target.
"""

from __future__ import annotations

from collections import deque

import numpy as np

RATE_FACTOR = 1.6
RESTART_SILENCE = 1.0  # s: no robot side restarts faster; a shorter gap on a clock that runs on is the same robot


class StatusGuard:
    def __init__(
        self,
        where: str,
        v_max,
        rate: float,
        lost_after: float,
        *,
        jitter: float = 0.01,
        tol: float = 0.01,
        window: float = 0.5,
    ):
        """``where``: the channel, for messages; ``v_max``: rad/s per joint (inf: unchecked); ``rate``: nominal Hz;
        ``jitter``: s the robot side may repeat a state (pybullet steps at 240 Hz); ``tol``: rad of quantisation."""
        self.where = where
        self.v_max = np.asarray(v_max, float)
        self.rate, self.lost_after, self.jitter, self.tol, self.window = rate, lost_after, jitter, tol, window
        self.fault: str | None = None
        self.epoch = 0
        self.came_back = ""  # how the last new source showed itself: the silence and the robot clock's step
        self._t: float | None = None  # robot clock of the last status (s)
        self._q: np.ndarray | None = None
        self._rx = 0.0  # time.monotonic() of its reception
        self._times: deque[float] = deque()

    def check(self, t: float, q: np.ndarray, now: float) -> str | None:
        """Admit a status stamped ``t`` (robot clock, s) with positions ``q``, received at ``now``; else the fault."""
        if self.fault is not None:
            return self.fault
        silence = now - self._rx
        if (
            self._t is None
            or (silence > self.lost_after and t < self._t)
            or (silence > RESTART_SILENCE and not 0 < t - self._t <= RESTART_SILENCE)
        ):
            # first status, or a restarted robot: its clock began again after a silence, or both clocks show a
            # silence longer than a restart takes. Silence on ours only (this process starved, statuses queued in
            # the socket) continues the source, and so does a shorter silence on both (a robot side that was itself
            # starved: the freshness check, not this one, judges a robot that went quiet).
            if self._t is not None:
                self.came_back = f"{silence:.3f} s without a status, the robot's clock {t - self._t:+.3f} s"
            self.epoch += 1
            self._times.clear()
        else:
            self.fault = self._violation(t, q)
        if self.fault is None:
            self._t, self._q, self._rx = t, q, now
            self._times.append(t)
            while self._times[0] <= t - self.window:  # sorted: the clock only advances
                self._times.popleft()
            if len(self._times) > RATE_FACTOR * self.rate * self.window:
                self.fault = (
                    f"{len(self._times)} statuses within {self.window:g} s of the robot's clock, over "
                    f"{RATE_FACTOR:g}x the nominal {self.rate:g} Hz: {self._hint}"
                )
        return self.fault

    @property
    def _hint(self) -> str:
        return f"a second publisher on {self.where}?"

    def _violation(self, t: float, q: np.ndarray) -> str | None:
        dt = t - self._t
        if dt <= 0:
            return f"status clock went back {-dt * 1e3:.3f} ms between two statuses: {self._hint}"
        step = np.abs(q - self._q)
        bound = 2.0 * self.v_max * (dt + self.jitter) + self.tol
        over = np.flatnonzero(step > bound)
        if over.size:
            j = int(over[0])
            return (
                f"status jumped {step[j]:.3f} rad on joint {j} in {dt * 1e3:.1f} ms (at most {bound[j]:.3f} rad "
                f"at {self.v_max[j]:g} rad/s): {self._hint}"
            )
        return None

"""The object's pose while the arm moves: a tracker fed from the live camera in its own loop, asked for predictions.

``Watch`` is what the reactive grasp tree passes between its parallel leaves: ``TrackObject`` feeds it frames as fast
as the camera and the tracker allow, ``Follow`` asks it where the object will be (``predict``) when it re-adapts the
running trajectory. Thread-safe: one writer (the tracking loop), any number of readers.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from qdgrasp.perception.segment import TablePlane
from qdgrasp.perception.track import Tracker, TrackState
from qdgrasp.platforms.camera import Frame

LOST_FOR = 1.0  # s (the frames' clock) without a good frame: the prediction is not trusted any more
REACQUIRE = 0.08  # m: how much farther a failing live track looks for the object (a push moves it centimetres a frame)


@dataclass(frozen=True)
class WatchStats:
    """What the tracking loop achieved: frames tracked, the wall-time rate of the tracker (its own work, and the
    loop's with the camera), frames where the track failed, losses (the tracker's ``lost``), regains after one."""

    frames: int
    tracker_hz: float
    loop_hz: float
    failed_frames: int
    losses: int
    regains: int
    latency_s: float  # median, frames' clock: from a frame's stamp to when its estimate was available


class Watch:
    """A live track of one object, started from a confirmed pose."""

    def __init__(self, name: str, T_W_O: np.ndarray, table: TablePlane | None = None):
        self.name = name
        self._tracker = Tracker(name, T_W_O, table, reacquire=REACQUIRE)
        self._lock = threading.Lock()
        self._state: TrackState | None = None
        self._last_good: float | None = None  # stamp
        self._track_s: list[float] = []
        self._loop: list[float] = []  # wall time of each loop end
        self._latency: list[float] = []
        self._failed = self._losses = self._regains = 0

    def update(self, frame: Frame, now: float | None = None) -> TrackState:
        """Track one frame; ``now``: the frames' clock when the estimate is ready (for the latency)."""
        state = self._tracker.update(frame)
        with self._lock:
            was_lost = self._state is not None and self._state.lost
            self._state = state
            self._track_s.append(state.runtime)
            self._loop.append(time.perf_counter())
            if now is not None:
                self._latency.append(max(0.0, now - frame.stamp))
            if state.frames_low:
                self._failed += 1
            else:
                self._last_good = frame.stamp
            self._losses += state.lost and not was_lost
            self._regains += was_lost and not state.lost
        return state

    def predict(self, t: float, now: float) -> tuple[np.ndarray, bool]:
        """(T_W_O at time ``t`` on the frames' clock, trusted): untrusted when the track is lost, or has had no
        good frame for ``LOST_FOR`` s before ``now``."""
        with self._lock:
            T = self._tracker.predict(t, now)
            stale = self._last_good is not None and now - self._last_good > LOST_FOR
            lost = self._state is not None and self._state.lost
            return T, not (lost or stale)

    @property
    def velocity(self) -> np.ndarray:
        """(6,) m/s and rad/s: the filtered velocity after the last frame."""
        with self._lock:
            return np.zeros(6) if self._state is None else self._state.velocity.copy()

    @property
    def speed(self) -> float:
        """m/s: the filtered linear speed after the last frame."""
        return float(np.linalg.norm(self.velocity[:3]))

    def stats(self) -> WatchStats:
        with self._lock:
            n = len(self._track_s)
            loop = np.diff(self._loop)
            return WatchStats(
                frames=n,
                tracker_hz=float(n / sum(self._track_s)) if n else 0.0,
                loop_hz=float(1.0 / np.mean(loop)) if len(loop) else 0.0,
                failed_frames=self._failed,
                losses=self._losses,
                regains=self._regains,
                latency_s=float(np.median(self._latency)) if self._latency else 0.0,
            )

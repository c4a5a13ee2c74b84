"""Task timeouts that a busy machine does not trip: a mission's ``timeout`` is seconds on an idle machine, and the
deadline stretches by how contended the machine is while the task runs (runnable processes per core, measured by
the kernel's load average), never shrinking back. A stuck task still times out; a slow one is not called stuck."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

MAX_PACE = (
    10.0  # a task never runs longer than 10x its timeout: a machine that much slower is not one to move a robot on
)


def machine_pace() -> float:
    """How many times slower than idle work runs here now: the 1-minute load average per core, within [1, MAX_PACE]."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # no load average on this system: count wall time alone
        return 1.0
    return min(MAX_PACE, max(1.0, load / (os.cpu_count() or 1)))


class Deadline:
    """``expired()`` once more than ``seconds`` x the largest pace seen since the start have passed."""

    def __init__(
        self,
        seconds: float,
        *,
        clock: Callable[[], float] = time.perf_counter,
        pace: Callable[[], float] = machine_pace,
    ):
        self.seconds, self._clock, self._pace = seconds, clock, pace
        self.start = clock()
        self.pace = 1.0

    @property
    def elapsed(self) -> float:
        return self._clock() - self.start

    @property
    def limit(self) -> float:
        """The deadline now, in wall seconds from the start."""
        return self.seconds * self.pace

    def expired(self) -> bool:
        self.pace = max(self.pace, self._pace())
        return self.elapsed > self.limit

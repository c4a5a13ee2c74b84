"""SIGINT and SIGTERM as a request to stop the mission, polled where it is safe to stop.

Installed first thing by ``qdgrasp run``, before the heavy imports: a KeyboardInterrupt raised during an import can
be swallowed there (trimesh imports its optional dependencies inside ``try/except BaseException``), and the mission
would then go on to move the arm. A flag cannot be swallowed: setup checks it between steps (nothing moves after a
stop request), the tick loop halts the running task (its motion is cancelled). Standard library only, so that
importing it costs nothing.
"""

from __future__ import annotations

import signal
import threading

from qdgrasp.errors import QDGraspError
from qdgrasp.stopflag import StopFlag

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class MissionStopped(QDGraspError):
    """A stop was requested (a signal, ``Executive.halt``) before the mission's motions began."""


class StopRequest:
    """A one-way flag: set by a signal handler or ``set()`` from any thread; the reason says who asked."""

    def __init__(self) -> None:
        self._flag = StopFlag()  # no lock: a second signal during the first handler must not deadlock it
        self.reason = ""  # "SIGINT", "SIGTERM", "halted"
        self._previous: dict[int, object] = {}

    @property
    def signum(self) -> int | None:
        return self._flag.signum

    def install(self) -> bool:
        """Route SIGINT and SIGTERM here (main thread only); False when that is not possible or already done."""
        if self._previous or threading.current_thread() is not threading.main_thread():
            return False
        for sig in SIGNALS:
            self._previous[sig] = signal.signal(sig, self._on_signal)
        return True

    def restore(self) -> None:
        """Put the handlers ``install`` replaced back."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _on_signal(self, signum: int, _frame) -> None:
        self.set(signal.Signals(signum).name)
        self._flag.on_signal(signum)  # which signal it was

    def set(self, reason: str = "halted") -> None:
        if not self._flag.is_set():
            self.reason = reason
        self._flag.set()

    def is_set(self) -> bool:
        return self._flag.is_set()

    def check(self, where: str) -> None:
        """MissionStopped if a stop was requested: called between setup steps."""
        if self._flag.is_set():
            raise MissionStopped(f"{self.reason} during {where}: stopped before any motion")

"""A one-way stop flag that signal handlers may set.

A ``threading.Event``'s ``set()`` takes a lock; a second signal delivered while the first handler is inside it runs
the handler again on the same thread, which then waits for a lock it holds itself, for ever. Seen: a sim-server that
outlived its parent, its main thread stuck in three nested SIGTERM handlers. Setting this flag is one assignment,
so a handler can be interrupted anywhere by another and neither blocks. Standard library only.
"""

from __future__ import annotations

import time

POLL_S = 0.01  # how often ``wait`` looks at the flag


class StopFlag:
    """``set``/``is_set``/``wait`` like a ``threading.Event`` that is never cleared; ``on_signal`` is a handler."""

    def __init__(self) -> None:
        self._set = False
        self.signum: int | None = None  # the first signal that set it

    def set(self) -> None:
        self._set = True

    def on_signal(self, signum: int, _frame=None) -> None:
        if self.signum is None:
            self.signum = signum
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float) -> bool:
        """Sleep until set or ``timeout`` s have passed; whether it is set (polled every ``POLL_S``)."""
        deadline = time.monotonic() + timeout
        while not self._set and (left := deadline - time.monotonic()) > 0:
            time.sleep(min(left, POLL_S))
        return self._set

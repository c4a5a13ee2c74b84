"""Real-time scheduling for the threads that carry robot I/O: a driver's command stream and its status receivers.

Why: on a shared machine (2 cores, a test suite or a training beside) the kernel's fair scheduler runs a thread that
waited on a socket when its turn comes: under the standard load of two busy processes a status waited 1.0-5.7 ms
(p99) before the driver read it, against 0.3-0.5 ms idle. A thread under ``SCHED_FIFO`` runs as soon as its message
arrives, ahead of every normal thread. libfranka asks the same of its control thread (``RealtimeConfig::kEnforce``).

Which threads: every thread a link starts, including the ones its libraries start for it (LCM's UDP multicast
provider receives in a C thread of its own and wakes the Python one through a pipe: both must be real-time, or the
message waits in the first). So the policy is inherited, not set per thread: the driver opens its links and starts
its stream inside ``inherited(mode)``, where the calling thread holds ``SCHED_FIFO`` and every thread created in
the block inherits it (pthreads' default). These threads wait passively (``select``, a timed sleep): they hold a
core only while they work.

Modes (``driver.realtime`` in platform.yaml):

- ``if_permitted`` (default): real-time when the OS allows it (root, ``CAP_SYS_NICE``, or an ``rtprio`` limit of at
  least ``PRIORITY`` in /etc/security/limits.conf), else normal; the block yields why not.
- ``enforce``: refuse (DriverError) when the OS refuses: for a real robot's 1 kHz loop.
- ``off``: normal scheduling.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Literal

from qdgrasp.errors import DriverError

Mode = Literal["if_permitted", "enforce", "off"]
PRIORITY = 40  # SCHED_FIFO 1-99: above every normal thread, below the kernel's interrupt threads (50)


def fifo(tid: int | None = None) -> bool:
    """Whether the thread ``tid`` (a ``threading.Thread.native_id``; None: the calling one) runs under SCHED_FIFO."""
    if not hasattr(os, "sched_getscheduler"):
        return False
    policy = os.sched_getscheduler(0 if tid is None else tid) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    return policy == os.SCHED_FIFO


@contextlib.contextmanager
def inherited(mode: Mode, what: str = "driver") -> Iterator[str]:
    """Threads started inside the block run under SCHED_FIFO at ``PRIORITY``; yields '' when they do, else why not
    (``enforce`` raises instead). The calling thread gets its own policy back when the block ends."""
    if mode == "off":
        yield "off (driver.realtime)"
        return
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY))
    except (OSError, AttributeError) as exc:  # EPERM without the privilege; AttributeError: not Linux
        why = f"{what}: real-time scheduling refused ({exc})"
        if mode == "enforce":
            raise DriverError(
                f"{why} and driver.realtime is 'enforce': run as root, grant CAP_SYS_NICE, or set an rtprio limit "
                f">= {PRIORITY}; or set driver.realtime: if_permitted"
            ) from None
        yield why
        return
    try:
        yield ""
    finally:
        os.sched_setscheduler(0, *before)

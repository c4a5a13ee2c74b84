"""A stop flag set from signal handlers survives signals arriving while its handler runs.

A ``threading.Event``'s ``set()`` takes a lock: a second signal delivered inside it runs the handler again on the
same thread, which then waits for ever for the lock it holds (a sim-server once outlived its parent that way, stuck
in three nested SIGTERM handlers). Here a timer fires every 50 us for half a second at a process whose handler is
the one under test; the process must finish on its own."""

from __future__ import annotations

import subprocess
import sys

import pytest

STORM = """
import signal, sys, time
from qdgrasp.stopflag import StopFlag
from qdgrasp.skills.mission.stop import StopRequest
which = sys.argv[1]
flag = StopFlag() if which == "flag" else StopRequest()
signal.signal(signal.SIGALRM, flag.on_signal if which == "flag" else flag._on_signal)
signal.setitimer(signal.ITIMER_REAL, 5e-5, 5e-5)
t0 = time.monotonic()
while time.monotonic() - t0 < 0.5:
    pass
signal.setitimer(signal.ITIMER_REAL, 0)
assert flag.is_set() and flag.signum == signal.SIGALRM
print("done")
"""


@pytest.mark.parametrize("which", ["flag", "stop_request"])
def test_a_storm_of_signals_does_not_deadlock_the_stop_flag(which):
    run = subprocess.run([sys.executable, "-c", STORM, which], capture_output=True, text=True, timeout=30)
    assert run.returncode == 0 and run.stdout.strip() == "done", (run.returncode, run.stderr[-2000:])

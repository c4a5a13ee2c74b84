"""What the harness records about the machine, and the standard background load it runs every benchmark beside.

The load is two processes spinning pure Python at the benchmark's own niceness (nice 0 when the harness runs at 0):
on the 2-core reference machine, one per core, as a test suite or a training beside a mission would.
Every loop stops with the block that started it.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import platform
import subprocess
import time
from pathlib import Path

BUSY = 2  # the standard background load: this many spinning processes


def _spin(stop) -> None:
    while not stop.is_set():
        sum(range(10_000))


@contextlib.contextmanager
def busy(n: int = BUSY):
    """``n`` processes spinning on a core each until the block ends (bounded: they stop with it)."""
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    procs = [ctx.Process(target=_spin, args=(stop,), daemon=True) for _ in range(n)]
    for p in procs:
        p.start()
    try:
        yield [p.pid for p in procs]
    finally:
        stop.set()
        for p in procs:
            p.join(5)
            if p.is_alive():
                p.kill()
                p.join(1)


def cpu_model() -> str:
    """The CPU model as /proc/cpuinfo names it (``platform.processor()`` is empty on Linux)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def git_commit(root: Path) -> str | None:
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "-uno"], capture_output=True, text=True, timeout=10
        ).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else None
    return None


def machine() -> dict:
    """Host, CPU model, cores (all and this process's), memory, Python: the record every result carries."""
    mem = None
    with contextlib.suppress(OSError, ValueError):
        mem = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    return {
        "host": platform.node(),
        "cpu_model": cpu_model(),
        "cpus": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)),
        "memory_gib": mem,
        "python": platform.python_version(),
        "os": platform.platform(),
        "nice": os.getpriority(os.PRIO_PROCESS, 0),
    }


def loadavg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())

"""The process's thread policy: how many threads numba's and torch's pools get, and how their idle workers wait.

Why: this stack runs on small machines shared with other work (2 cores, a test suite or a training beside). A
parallel region pays a fork/join barrier on every call, and when its threads outnumber the free cores the barrier
waits for a descheduled thread: a single IK solve took 10 ms with 2 threads against 0.18 ms with one under load,
a pose estimate 4.6 s against 0.7 s. So:

- numba (the IK and collision kernels): the cores this process may use (its CPU affinity), and the kernels choose
  per call: a batch under ``PARALLEL_MIN`` targets runs a serially compiled kernel (platforms/kinematics/solver.py),
  a big batch spreads over the cores, where the barrier's cost is small against the work.
- torch (perception): one intra-op and one inter-op thread; its kernels are a few thousand points times a few hundred
  hypotheses, too small to pay for a barrier.
- OpenMP workers wait passively (``OMP_WAIT_POLICY=PASSIVE``, ``KMP_BLOCKTIME=0``): between regions they sleep
  instead of spinning on a core another process (or our own next thread) needs.

Overrides, read once at import: ``QDGRASP_NUMBA_THREADS``, ``QDGRASP_TORCH_THREADS`` (each capped at the cores), and
an ``OMP_WAIT_POLICY`` / ``KMP_BLOCKTIME`` already in the environment wins. Training's evaluation workers set one
numba thread (skills/grasp/train/workers.py): there the workers are the parallelism. ``QDGRASP_THREADS_REPORT=FILE``:
the process writes what its pools ran with (``settings()``) to FILE as JSON when it exits (bench/all.py's records).
The OpenMP settings are read when a library's OpenMP runtime loads, so this module must be imported before numba
starts its pool and before torch is imported: ``platforms/kinematics/chain.py`` and ``perception/threads.py`` import
it first.
"""

from __future__ import annotations

import os

from qdgrasp.errors import ConfigError

NUMBA_ENV = "QDGRASP_NUMBA_THREADS"
TORCH_ENV = "QDGRASP_TORCH_THREADS"
PASSIVE_WAITS = {"OMP_WAIT_POLICY": "PASSIVE", "KMP_BLOCKTIME": "0"}
TORCH_DEFAULT = 1

REPORT_ENV = "QDGRASP_THREADS_REPORT"

for _key, _value in PASSIVE_WAITS.items():
    os.environ.setdefault(_key, _value)


def cores() -> int:
    """The CPUs this process may run on (its affinity, which a container or ``taskset`` narrows), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def _override(env: str) -> int | None:
    text = os.environ.get(env, "").strip()
    if not text:
        return None
    try:
        wanted = int(text)
    except ValueError:
        raise ConfigError(f"{env}={text!r}: expected a positive whole number of threads") from None
    if wanted < 1:
        raise ConfigError(f"{env}={text!r}: expected a positive whole number of threads")
    return wanted


def numba_threads() -> int:
    """numba's thread count: ``QDGRASP_NUMBA_THREADS`` (capped at the cores), else the cores."""
    wanted = _override(NUMBA_ENV)
    return cores() if wanted is None else min(wanted, cores())


def torch_threads() -> int:
    """torch's intra-op thread count: ``QDGRASP_TORCH_THREADS`` (capped at the cores), else 1."""
    wanted = _override(TORCH_ENV)
    return TORCH_DEFAULT if wanted is None else min(wanted, cores())


def configure_numba():
    """Set numba's thread count (within the pool size numba was started with); returns the numba module.

    numba's OpenMP layer and torch share one libgomp, whose thread count numba's call also sets: torch's count is
    set again after it when torch is already imported."""
    import sys

    import numba

    numba.set_num_threads(max(1, min(numba.config.NUMBA_NUM_THREADS, numba_threads())))
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(torch_threads())
    return numba


def configure_torch():
    """Set torch's intra-op count and one inter-op thread (only while torch still allows it); returns torch."""
    import contextlib

    import torch

    torch.set_num_threads(torch_threads())
    with contextlib.suppress(RuntimeError):  # already set, or parallel work already ran: intra-op is what matters
        torch.set_num_interop_threads(1)
    return torch


def settings() -> dict:
    """What this process runs with, for benchmark records (reads the pools only when already imported)."""
    import sys

    out: dict = {"cores": cores(), **{k: os.environ.get(k) for k in PASSIVE_WAITS}}
    out.update({k: os.environ.get(k) for k in (NUMBA_ENV, TORCH_ENV, "OMP_NUM_THREADS", "NUMBA_NUM_THREADS")})
    if "numba" in sys.modules:
        out["numba_threads"] = sys.modules["numba"].get_num_threads()
    if "torch" in sys.modules:
        torch = sys.modules["torch"]
        out["torch_threads"] = torch.get_num_threads()
        out["torch_interop_threads"] = torch.get_num_interop_threads()
    return out


def _report(path: str) -> None:
    import contextlib
    import json

    with contextlib.suppress(OSError), open(path, "w") as f:
        json.dump(settings(), f)


_report_to = os.environ.pop(REPORT_ENV, "")  # this process's alone: its children (pool workers) do not inherit it
if _report_to:
    import atexit

    atexit.register(_report, _report_to)

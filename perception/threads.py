"""torch, with its thread counts set once for this machine before perception's first kernel runs.

Perception's kernels are small (a few thousand points times a few hundred hypotheses per call): torch's default of
one intra-op thread per core only adds contention, and on a busy machine the threads oversubscribe the cores (an
estimate took 3.4 s with 2 threads against 1.0 s with one at load ~4, docs/benchmarks.md). So one thread, unless
``QDGRASP_TORCH_THREADS`` says otherwise (never more than the cores). Every perception module imports torch from
here: ``from qdgrasp.perception.threads import torch``.
"""

from __future__ import annotations

import contextlib
import os

import torch

from qdgrasp.errors import ConfigError

ENV = "QDGRASP_TORCH_THREADS"


def machine_threads() -> int:
    """The intra-op thread count for this machine: ``QDGRASP_TORCH_THREADS`` (capped at the cores), else 1."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    text = os.environ.get(ENV, "").strip()
    if not text:
        return 1
    try:
        wanted = int(text)
    except ValueError:
        raise ConfigError(f"{ENV}={text!r}: expected a positive whole number of threads") from None
    if wanted < 1:
        raise ConfigError(f"{ENV}={text!r}: expected a positive whole number of threads")
    return min(wanted, cores)


def set_threads() -> int:
    """Set torch's intra- and inter-op thread counts for this machine (inter-op only while torch allows it)."""
    n = machine_threads()
    torch.set_num_threads(n)
    # already set, or parallel work already ran: the intra-op count is the one that matters
    with contextlib.suppress(RuntimeError):
        torch.set_num_interop_threads(1)
    return n


THREADS = set_threads()

"""torch, with its thread counts set by the process's thread policy (qdgrasp/threads.py) before perception's first
kernel runs: one intra-op thread unless ``QDGRASP_TORCH_THREADS`` says otherwise, passive OpenMP waits. Every
perception module imports torch from here: ``from qdgrasp.perception.threads import torch``.
"""

from __future__ import annotations

import os  # noqa: F401  (tests read threads.os)

from qdgrasp import threads as _policy  # sets the OpenMP waits before torch's runtime loads

ENV = _policy.TORCH_ENV
machine_threads = _policy.torch_threads
torch = _policy.configure_torch()
THREADS = torch.get_num_threads()

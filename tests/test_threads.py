"""The thread policy (qdgrasp/threads.py) as a fresh process sees it: counts set at import, overrides, passive waits."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from qdgrasp import threads
from qdgrasp.errors import ConfigError

PROBE = """
import json, os, sys
if "one-cpu" in sys.argv:
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
if "torch-first" in sys.argv:
    import qdgrasp.perception.threads  # noqa: F401
import numba
import qdgrasp.platforms.kinematics.chain  # noqa: F401  (sets numba's threads)
from qdgrasp.perception.threads import torch
print(json.dumps({"numba": numba.get_num_threads(), "torch": torch.get_num_threads(),
                  "interop": torch.get_num_interop_threads(), "wait": os.environ.get("OMP_WAIT_POLICY"),
                  "blocktime": os.environ.get("KMP_BLOCKTIME"), "cores": len(os.sched_getaffinity(0)),
                  "report_env": os.environ.get("QDGRASP_THREADS_REPORT")}))
"""
POLICY_ENV = ("OMP_WAIT_POLICY", "KMP_BLOCKTIME", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "QDGRASP_")


def probe(*args: str, **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if not k.startswith(POLICY_ENV)}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, *args], env={**clean, **env}, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_fresh_process_gets_the_cores_for_numba_one_torch_thread_and_passive_waits():
    got = probe()
    assert got["numba"] == got["cores"] == len(os.sched_getaffinity(0))
    assert (got["torch"], got["interop"]) == (1, 1)
    assert (got["wait"], got["blocktime"]) == ("PASSIVE", "0")


def test_torch_keeps_its_count_when_numba_starts_after_it():
    # numba's OpenMP layer and torch share one libgomp: numba's thread count call also set torch's
    got = probe("torch-first")
    assert (got["numba"], got["torch"]) == (len(os.sched_getaffinity(0)), 1)


def test_a_narrower_affinity_narrows_numba():
    assert probe("one-cpu")["numba"] == 1


def test_overrides_are_capped_at_the_cores_and_user_waits_win():
    cores = len(os.sched_getaffinity(0))
    got = probe(QDGRASP_NUMBA_THREADS="1", QDGRASP_TORCH_THREADS="64", OMP_WAIT_POLICY="ACTIVE")
    assert (got["numba"], got["torch"], got["wait"]) == (1, cores, "ACTIVE")


@pytest.mark.parametrize("env", [threads.NUMBA_ENV, threads.TORCH_ENV])
@pytest.mark.parametrize("value", ["two", "0"])
def test_a_bad_override_names_the_variable(monkeypatch, env, value):
    monkeypatch.setenv(env, value)
    with pytest.raises(ConfigError, match=env):
        threads.numba_threads() if env == threads.NUMBA_ENV else threads.torch_threads()


def test_a_process_reports_the_counts_its_pools_ran_with_and_its_children_do_not(tmp_path):
    # bench/all.py records what each benchmark process ran with, not what the harness expects it to
    report = tmp_path / "threads.json"
    got = probe(QDGRASP_THREADS_REPORT=str(report), QDGRASP_NUMBA_THREADS="1")
    ran = json.loads(report.read_text())
    assert (ran["numba_threads"], ran["torch_threads"], ran["torch_interop_threads"]) == (1, 1, 1)
    assert ran["OMP_WAIT_POLICY"] == "PASSIVE" and ran["cores"] == got["cores"]
    assert got["report_env"] is None  # taken out of the environment: a pool worker would overwrite the report

"""bench/all.py's table writer: only the marked blocks change, the prose around them stays; ratios point one way."""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("bench_all", Path(__file__).resolve().parents[1] / "bench" / "all.py")
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)
registry = sys.modules["_registry"]  # imported by bench/all.py from bench/


def test_a_marked_block_is_replaced_and_the_prose_around_it_kept():
    text = "intro\n<!-- bench:ik -->\nold table\n<!-- /bench:ik -->\noutro by another author\n"
    out = harness.replace_block(text, "ik", "new table")
    assert out == "intro\n<!-- bench:ik -->\nnew table\n<!-- /bench:ik -->\noutro by another author\n"
    assert harness.replace_block(out, "ik", "new table") == out  # idempotent


def test_a_missing_block_is_appended_and_an_unclosed_one_refused():
    assert harness.replace_block("prose\n", "sim", "t").endswith(
        "prose\n\n<!-- bench:sim -->\nt\n<!-- /bench:sim -->\n"
    )
    with pytest.raises(ValueError, match="no closing"):
        harness.replace_block("<!-- bench:sim -->\nt\n", "sim", "u")


def test_idle_and_loaded_stand_side_by_side_only_at_one_size():
    """A full idle run beside an older quick loaded record: the table would set 30 poses against 1."""
    quick = {"size": "quick", "date": "2026-12-17T08:03:04Z"}
    full = {"size": "full", "date": "2026-12-17T16:13:16Z"}
    assert harness.comparable({"idle": full, "loaded": quick}) == {"idle": full}
    assert harness.comparable({"idle": quick, "loaded": {**full, "size": "quick"}}) == {
        "idle": quick,
        "loaded": {**full, "size": "quick"},
    }
    assert harness.comparable({}) == {}


@pytest.mark.parametrize(
    ("kind", "idle", "loaded", "worse"),
    [("time", 1.0, 3.0, 3.0), ("rate", 300.0, 100.0, 3.0), ("time", 2.0, 1.0, 0.5), ("accuracy", 90.0, 50.0, None)],
)
def test_slowdown_is_how_many_times_worse_under_load(kind, idle, loaded, worse):
    assert harness.slowdown(kind, idle, loaded) == worse


def test_every_benchmark_names_an_existing_script_and_its_output():
    root = Path(harness.ROOT)
    for b in harness.BENCHES:
        assert any("{out" in a for a in b.command), b.name
        assert b.script is None or (root / b.script).exists(), b.name


def test_every_bench_script_is_registered_once_and_records_do_not_collide():
    """A script in bench/ that bench/all.py does not run publishes numbers no single command reproduces."""
    scripts = {p.name for p in (Path(harness.ROOT) / "bench").glob("*.py") if not p.name.startswith("_")}
    registered = [Path(b.script).name for b in harness.BENCHES if b.script]
    assert sorted(scripts - registry.NOT_BENCHMARKS - set(registered)) == []
    assert len(registered) == len(set(registered))
    assert scripts >= registry.NOT_BENCHMARKS  # no stale exemption
    records = [b.record_file for b in harness.BENCHES]
    assert len(records) == len(set(records))


def test_the_shown_command_leaves_out_the_runs_own_paths_and_their_flags():
    argv = ["bench/qd.py", "--out", "{outdir}", "--checkpoints", "{outdir}/checkpoints", "--budget", "5"]
    assert harness.without(argv, "{out") == ["bench/qd.py", "--budget", "5"]
    assert harness.shown(["-m", "qdgrasp.skills.cli", "bench", "adapt"]) == "qdgrasp bench adapt"


def _gone(pid: int) -> bool:
    """Dead or a zombie (killed, not yet reaped by its new parent)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


def test_a_benchmarks_leftover_children_are_stopped_and_a_timeout_stops_the_script(tmp_path):
    # a benchmark's pool workers outlived it when only the script was killed; now its whole process group stops
    spawn = "import subprocess, sys; p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)'])"
    with (tmp_path / "log").open("w") as log:
        rc = harness.run_bounded([sys.executable, "-c", spawn + "; print(p.pid, flush=True)"], {}, log, 600)
    assert rc == 0
    grandchild = int((tmp_path / "log").read_text().split()[-1])
    for _ in range(100):  # SIGTERM delivered before run_bounded returned; the reaping is the new parent's
        if _gone(grandchild):
            break
        time.sleep(0.1)
    assert _gone(grandchild)
    with (tmp_path / "log2").open("w") as log:
        assert harness.run_bounded([sys.executable, "-c", "import time; time.sleep(600)"], {}, log, 1) == "timeout"

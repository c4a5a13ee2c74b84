"""bench/all.py's table writer: only the marked blocks change, the prose around them stays; ratios point one way."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("bench_all", Path(__file__).resolve().parents[1] / "bench" / "all.py")
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)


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
        script = next((a for a in b.command if a.endswith(".py")), None)
        assert script is None or (root / script).exists(), b.name


def test_the_shown_command_leaves_out_the_runs_own_paths_and_their_flags():
    argv = ["bench/qd.py", "--out", "{outdir}", "--checkpoints", "{outdir}/checkpoints", "--budget", "5"]
    assert harness.without(argv, "{out") == ["bench/qd.py", "--budget", "5"]
    assert harness.shown(["-m", "qdgrasp.skills.cli", "bench", "adapt"]) == "qdgrasp bench adapt"

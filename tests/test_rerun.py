"""Rerun recordings: written live by the executive's monitor and from a finished run's logs, then read back with
the rerun SDK (entities, time ranges). Skipped without rerun-sdk (pip install 'qdgrasp[rerun]')."""

from __future__ import annotations

import json
import textwrap
import time
from pathlib import Path

import numpy as np
import py_trees
import pytest

rr = pytest.importorskip("rerun", reason="rerun-sdk is not installed: pip install 'qdgrasp[rerun]'")

from rerun.chunk import RrdReader  # noqa: E402

from qdgrasp.errors import QDGraspError  # noqa: E402
from qdgrasp.skills.monitor.btlog import save_tree  # noqa: E402
from qdgrasp.skills.monitor.rrd import RerunRecorder, replay_to_rrd  # noqa: E402
from qdgrasp.skills.tree import TickLogger, build, load_tree  # noqa: E402

TREE = """
    tree:
      sequence:
        name: main
        memory: true
        children:
          - behaviour: SetBlackboard
            inputs: {value: [[1, 0, 0, 0.5], [0, 1, 0, 0.1], [0, 0, 1, 0.2], [0, 0, 0, 1]]}
            outputs: {key: "{pose}"}
          - behaviour: SetBlackboard
            inputs: {value: 3}
            outputs: {key: "{count}"}
          - behaviour: Wait
            inputs: {seconds: 0.05}
          - guard:
              name: gate
              condition: {key: "{count}", equals: 3}
              child: {behaviour: Log, inputs: {message: done}}
"""


def contents(path: Path) -> dict[str, dict]:
    """entity -> {"rows": n, "tick": (first, last)} of a recording, read back with the SDK."""
    out: dict[str, dict] = {}
    for chunk in RrdReader(path).stream():
        if chunk.is_static or chunk.entity_path.startswith("/__"):
            out.setdefault(chunk.entity_path, {"rows": 0, "tick": None})["rows"] += chunk.num_rows
            continue
        ticks = chunk.to_record_batch().column("tick").to_pylist()
        entry = out.setdefault(chunk.entity_path, {"rows": 0, "tick": (min(ticks), max(ticks))})
        entry["rows"] += chunk.num_rows
        entry["tick"] = (min(entry["tick"][0], min(ticks)), max(entry["tick"][1], max(ticks)))
    return out


def statuses(path: Path, entity: str) -> list[float]:
    values = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            column = next(n for n in batch.schema.names if n.startswith("Scalars"))
            values += [v[0] for v in batch.column(column).to_pylist()]
    return values


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "recorded.yaml"
    path.write_text(textwrap.dedent(TREE))
    return load_tree(path)


def tick_to_end(spec, folder: Path, monitor=None) -> int:
    py_trees.blackboard.Blackboard.clear()
    tree = py_trees.trees.BehaviourTree(build(spec))
    tree.setup()
    save_tree(spec, folder / "task1_tree.json")
    if monitor is not None:
        monitor.attach(tree, spec)
    ticks, deadline = 0, time.monotonic() + 10
    with TickLogger(folder / "task1_ticks.jsonl").attach(tree):
        while tree.root.status not in (py_trees.common.Status.SUCCESS, py_trees.common.Status.FAILURE):
            assert time.monotonic() < deadline, "the tree did not finish"
            tree.tick()
            ticks += 1
            time.sleep(0.005)
    if monitor is not None:
        monitor.detach(tree)
    return ticks


def test_live_recording_has_every_node_on_one_timeline(tmp_path, spec):
    with RerunRecorder(tmp_path / "live.rrd") as recorder:
        ticks = tick_to_end(spec, tmp_path, recorder)
    assert recorder.errors == []
    found = contents(tmp_path / "live.rrd")
    nodes = {"/tree/" + n.name for n in spec.walk()} | {"/tree/gate_condition"}
    assert nodes <= set(found)
    # attach (1), one per tick, detach: the statuses span the run
    assert found["/tree/main"]["tick"] == (1, ticks + 1)
    assert statuses(tmp_path / "live.rrd", "/tree/main") == [0, 1, 2]  # idle, running, success
    assert statuses(tmp_path / "live.rrd", "/tree/gate_condition")[-1] == 2
    assert not any(e.startswith("/robot") for e in found)  # a tree without a robot context records statuses only


def test_replay_from_a_run_folder(tmp_path, spec):
    ticks = tick_to_end(spec, tmp_path)
    (tmp_path / "report.json").write_text(
        json.dumps(
            {"results": [{"log": str(tmp_path / "task1_ticks.jsonl"), "final_poses": {"mug": np.eye(4).tolist()}}]}
        )
    )
    assert replay_to_rrd(tmp_path, tmp_path / "replay.rrd") == ticks
    found = contents(tmp_path / "replay.rrd")
    assert {"/tree/main", "/tree/Wait", "/tree/gate_condition", "/blackboard/pose", "/blackboard/count"} <= set(found)
    assert "/world/truth/mug" in found and found["/tree/main"]["tick"][0] == 1
    assert statuses(tmp_path / "replay.rrd", "/tree/main") == [1, 2]
    with pytest.raises(QDGraspError, match=r"\.rrd"):
        replay_to_rrd(tmp_path, tmp_path / "replay.txt")


@pytest.mark.slow
def test_a_mission_recording_has_camera_robot_and_world(tmp_path, caplog):
    from qdgrasp.skills.cli import main

    out = tmp_path / "demo.rrd"
    assert main(["run", "demo", "--runs", str(tmp_path / "runs"), "--rerun", str(out)]) == 0
    assert not [r.getMessage() for r in caplog.records if r.name == "qdgrasp.monitor"]  # nothing failed to log
    found = contents(out)
    expected = {
        "/world/camera",
        "/world/camera/rgb",
        "/world/camera/depth",
        "/world/detection",
        "/world/hypotheses/0",
        "/world/plan",
        "/world/tcp",
        "/world/tcp_path",
        "/world/truth/mug",
        "/robot/joints",
        "/tree/grasp",
        "/tree/perceive/Detect",
    }
    assert expected <= set(found), sorted(expected - set(found))
    first, last = found["/robot/joints"]["tick"]
    assert last - first > 50 and first <= found["/tree/grasp"]["tick"][1] <= last  # one timeline
    assert statuses(out, "/tree/grasp")[-1] == 2
    run = next((tmp_path / "runs").iterdir())
    assert main(["replay", str(run), "--rerun", str(tmp_path / "again.rrd")]) == 0
    assert "/world/truth/mug" in contents(tmp_path / "again.rrd")

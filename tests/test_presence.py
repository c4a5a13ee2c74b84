"""Presence and names in the grasp task: an ambiguous or unknown name fails with its own code before any repertoire
lookup; an object that is not in view fails ``not_found`` in one look (the calibrated presence decision,
perception/presence.json), while a present one is still found; torch's threads are set for the machine."""

from __future__ import annotations

import json
import time

import numpy as np
import py_trees
import pytest
from conftest import PLATFORMS, platform_where
from py_trees.common import Status

from qdgrasp.errors import ConfigError, PerceptionError
from qdgrasp.objects import load_object, rest_pose
from qdgrasp.perception.geometry import model_geometry
from qdgrasp.perception.locate import locate
from qdgrasp.perception.metrics import pose_errors
from qdgrasp.perception.presence import FEATURES, calibration, presence_score, vector
from qdgrasp.platforms import load_platform
from qdgrasp.sim.camera import render
from qdgrasp.skills.bench.scenes import SceneMaker, look_at
from qdgrasp.skills.mission import Executive, Mission
from qdgrasp.skills.mission.session import open_session
from qdgrasp.skills.tree import build, load_tree

BOXES = [{"name": "cracker_box", "pose": [0.55, 0.12, 0.3]}, {"name": "pudding_box", "pose": [0.5, -0.12, 1.0]}]


def _camera_platform() -> str:
    return platform_where("has a camera", lambda p: bool(p.config.cameras))


def _mission(objects: list[dict], obj: str, timeout: float = 120) -> Mission:
    ships = [n for n in PLATFORMS if (load_platform(n).folder / "repertoires" / f"{obj}.npz").is_file()]
    name = platform_where(  # one that can grasp obj; for an object no platform ships (the errors), any camera
        f"has a camera (and a repertoire of {obj})",
        lambda p: bool(p.config.cameras) and (p.name in ships or not ships),
    )
    return Mission.model_validate(
        {
            "platform": name,
            "world": {"kind": "sim", "camera": next(iter(load_platform(name).config.cameras)), "objects": objects},
            "tasks": [{"tree": "grasp", "params": {"object": obj}, "timeout": timeout}],
        }
    )


def _run_grasp_tree(mission: Mission, tmp_path, limit_s: float = 300.0) -> tuple[str, list[dict]]:
    """Run the real grasp tree on the mission's world, bypassing only the executive's up-front name check (it
    would refuse the name before the tree runs); returns the root's status and the recorded failures."""
    with open_session(mission, artefacts=tmp_path) as session:
        spec = load_tree("grasp", mission.tasks[0].params)
        root = build(spec, session.context)
        tree = py_trees.trees.BehaviourTree(root)
        py_trees.blackboard.Blackboard.clear()
        tree.setup(context=session.context)
        end = time.monotonic() + limit_s  # a bound on the loop, not a timing assertion
        while root.status not in (Status.SUCCESS, Status.FAILURE) and time.monotonic() < end:
            tree.tick()
            time.sleep(0.02)
        status = root.status.name
        root.stop(Status.INVALID)
        return status, list(py_trees.blackboard.Blackboard.storage.get("/failures") or [])


@pytest.mark.parametrize("name, code", [("box", "ambiguous_name"), ("zebra", "unknown_object")])
def test_a_name_that_fits_no_single_object_fails_with_its_own_code_before_the_repertoire(tmp_path, name, code):
    status, failures = _run_grasp_tree(_mission(BOXES, name), tmp_path)
    assert status == "FAILURE"
    assert [f["code"] for f in failures] == [code], failures  # not retried, not no_repertoire
    assert "SelectRepertoire" in failures[0]["node"], failures


def test_the_mug_out_of_view_fails_not_found_in_one_look(tmp_path):
    # the mug stands far to the side, outside the front camera's field of view; two boxes are in view
    world = [*BOXES, {"name": "mug", "pose": [0.45, 0.75, 0.0]}]
    report = Executive(_mission(world, "mug"), "test", runs=tmp_path, progress=lambda *_: None).run()
    (result,) = report.results
    assert result.status == "FAILURE", report.table()
    assert result.reason == "not_found", report.table()
    assert [f["code"] for f in result.failures] == ["not_found"], result.failures  # one look, no track_lost


# -- perception on its own ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def maker():
    p = load_platform(_camera_platform())
    m = SceneMaker(p, next(iter(p.config.cameras)), seed=11)
    yield m
    m.close()


def _frame(maker, objects: dict[str, tuple], eye=(1.0, 0.0, 0.55), at=(0.55, 0.0, 0.03)):
    """A frame of ``objects`` ({name: (x, y, yaw[, stable face])}) seen from ``eye``."""
    w = maker.world
    for key in list(maker._keys):
        w.remove_object(key)
    maker._keys = []
    for name, (x, y, yaw, *face) in objects.items():
        w.add_object(name, rest_pose(load_object(name), xy=(x, y), yaw=yaw, face=(face or [None])[0]), key=name)
        maker._keys.append(name)
    w.step(120)
    T = look_at(np.array(eye), np.array(at))
    return render(w.client, maker.camera, T_W_C=T, noise="d435", rng=np.random.default_rng(0))


def test_a_target_replaced_by_another_object_is_not_found_and_the_other_object_is(maker):
    frame = _frame(maker, {"mustard_bottle": (0.55, 0.0, 0.4), "pudding_box": (0.5, -0.2, 1.0)})
    with pytest.raises(PerceptionError, match="not in view"):
        locate(frame, "bleach_cleanser")
    est = locate(frame, "mustard_bottle")
    assert np.linalg.norm(est.best.T_W_O[:2, 3] - [0.55, 0.0]) < 0.05


def test_a_target_out_of_view_is_not_found_and_a_present_one_is(maker):
    frame = _frame(maker, {"pudding_box": (0.55, -0.1, 1.0), "cracker_box": (0.6, 0.12, 0.3), "mug": (0.4, 0.8, 0)})
    assert np.count_nonzero(frame.segmentation == maker.world.object_body("mug")) == 0  # really out of view
    with pytest.raises(PerceptionError, match="not in view"):
        locate(frame, "mug")
    est = locate(frame, "pudding_box")
    assert np.linalg.norm(est.best.T_W_O[:2, 3] - [0.55, -0.1]) < 0.05


ABOVE, SIDE = dict(eye=(0.6, 0.02, 0.75), at=(0.55, 0.0, 0.0)), dict(eye=(1.05, 0.1, 0.2), at=(0.55, 0.0, 0.05))


# seen from above, a mug's or a bowl's inside is too low above the table to be segmented: scored against the bare
# region, the model's own inside counted against it and a present mug was lost (its agreement 0.45-0.56)
@pytest.mark.parametrize("name, view", [("mug", ABOVE), ("bowl", ABOVE), ("mug", SIDE), ("bowl", SIDE)])
def test_a_present_target_is_found_from_above_and_from_the_side(maker, name, view):
    frame = _frame(maker, {name: (0.55, 0.0, 0.5), "cracker_box": (0.5, 0.25, 0.2)}, **view)
    est = locate(frame, name)
    assert np.linalg.norm(est.best.T_W_O[:2, 3] - [0.55, 0.0]) < 0.05
    assert est.stats["presence"] >= calibration()["threshold"]


# a mug lying on its side with the handle turned up (faces 5, 6) was placed by the centroid of every model point
# facing the camera, its inside below the wall too: 3 cm low, beyond ICP's reach (agreement 0.25-0.45, lost)
@pytest.mark.parametrize("view", [ABOVE, SIDE], ids=["above", "side"])
@pytest.mark.parametrize("face", [1, 2, 5, 6])
def test_a_mug_lying_on_its_side_is_found_and_its_pose_is_right(maker, face, view):
    frame = _frame(maker, {"mug": (0.55, 0.0, 0.7, face), "cracker_box": (0.5, 0.25, 0.2)}, **view)
    est = locate(frame, "mug")
    T = maker.world.object_pose("mug")
    right = [pose_errors(model_geometry("mug"), h.T_W_O, T)["success"] for h in est.hypotheses]
    assert est.stats["presence"] >= calibration()["threshold"]
    # first, or among the hypotheses behind a tie the estimate reports (from above, face 1: 0.862 against 0.862)
    assert right[0] or (any(right) and est.gap < 0.01), (right, est.gap)


@pytest.mark.parametrize("view", [ABOVE, SIDE])
@pytest.mark.parametrize("asked, there", [("mug", "bowl"), ("bowl", "mug"), ("mug", "tomato_soup_can")])
def test_an_absent_target_is_not_found_from_above_and_from_the_side(maker, asked, there, view):
    frame = _frame(maker, {there: (0.55, 0.0, 0.5), "cracker_box": (0.5, 0.25, 0.2)}, **view)
    with pytest.raises(PerceptionError, match="not in view"):
        locate(frame, asked)


def test_a_declared_part_not_seen_counts_against_presence_and_an_object_without_one_is_not_penalised():
    f = dict.fromkeys(FEATURES, 1.0)
    missing = {share: vector({**f, "part_share": share})["part_missing"] for share in (None, 1.2, 0.7, 0.0, -0.3)}
    assert missing == pytest.approx({None: 0.0, 1.2: 0.0, 0.7: 0.3, 0.0: 1.0, -0.3: 1.0})
    model = {"weights": {"part_missing": -1.0}, "bias": 0.0}  # a model that reads it: a handle nowhere lowers it
    assert presence_score({**f, "part_share": 0.0}, model) < presence_score({**f, "part_share": 0.8}, model)


def test_a_malformed_calibration_names_the_file(tmp_path):
    bad = tmp_path / "presence.json"
    bad.write_text(json.dumps({"weights": {"log_size": 1.0}, "bias": 0.0, "threshold": 0.5}))
    with pytest.raises(ConfigError, match=r"presence\.json.*log_size"):
        calibration(bad)


# -- threads -----------------------------------------------------------------------------------------------------
def test_torch_runs_with_the_threads_set_for_the_machine(monkeypatch):
    from qdgrasp.perception import threads
    from qdgrasp.perception.score import torch

    assert torch.get_num_threads() == threads.THREADS == threads.machine_threads() == 1
    monkeypatch.setenv(threads.ENV, "64")
    assert 1 <= threads.machine_threads() <= len(threads.os.sched_getaffinity(0))  # never more than the cores
    monkeypatch.setenv(threads.ENV, "two")
    with pytest.raises(ConfigError, match=threads.ENV):
        threads.machine_threads()

"""Leaf follows py_trees' lifecycle: tick() and stop() are py_trees' own; failures and halts go through the hooks."""

from __future__ import annotations

import textwrap
from typing import ClassVar

import py_trees
import pytest
from py_trees.common import Status

from qdgrasp.skills.tree import Failure, Leaf, Port, build, load_tree, names, register, registry

UPDATES: list[str] = []


@register("TestInitFails")
class InitFails(Leaf):
    """Fails in initialise while ``fail_first`` activities remain; counts its updates."""

    inputs: ClassVar = {"fail_first": Port(int, default=1)}

    def initialise(self) -> None:
        self.activities = getattr(self, "activities", 0) + 1
        if self.activities <= self.read("fail_first"):
            raise Failure("no_ik", f"activity {self.activities}")

    def update(self) -> Status:
        UPDATES.append(self.name)
        return Status.SUCCESS


@register("TestInitFailsDeeper")
class InitFailsDeeper(InitFails):
    """Extends initialise: what follows a failing super().initialise() does not run."""

    def initialise(self) -> None:
        super().initialise()
        UPDATES.append("after super")


@pytest.fixture(autouse=True)
def clean():
    py_trees.blackboard.Blackboard.clear()
    UPDATES.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def leaf(tmp_path, behaviour: str) -> Leaf:
    path = tmp_path / "t.yaml"
    path.write_text(textwrap.dedent(f"tree: {{behaviour: {behaviour}, name: it}}\n"))
    return build(load_tree(path))


def test_no_behaviour_overrides_py_trees_tick_or_stop():
    base = py_trees.behaviour.Behaviour
    for name in names():
        cls = registry.get(name)
        assert cls.tick is base.tick and cls.stop is base.stop, name


@pytest.mark.parametrize("behaviour", ["TestInitFails", "TestInitFailsDeeper"])
def test_a_failure_in_initialise_fails_the_tick_without_update_and_the_next_activity_starts_afresh(tmp_path, behaviour):
    node = leaf(tmp_path, behaviour)
    node.tick_once()
    assert node.status == Status.FAILURE and node.feedback_message == "no_ik: activity 1"
    assert py_trees.blackboard.Blackboard.get("/failure") == {"node": "it", "code": "no_ik", "message": "activity 1"}
    assert UPDATES == []  # neither update nor the rest of the subclass's initialise ran
    node.tick_once()
    assert node.status == Status.SUCCESS
    expected = ["after super", "it"] if behaviour == "TestInitFailsDeeper" else ["it"]
    assert expected == UPDATES


def test_a_halt_reaches_terminate_with_invalid_and_cancels(tmp_path):
    terminated = []

    @register("TestRecordsTerminate")
    class Records(Leaf):
        def update(self) -> Status:
            return Status.RUNNING

        def cancel(self) -> None:
            terminated.append("cancel")

        def terminate(self, new_status: Status) -> None:
            terminated.append(new_status)
            super().terminate(new_status)

    node = leaf(tmp_path, "TestRecordsTerminate")
    node.tick_once()
    node.stop(Status.INVALID)  # what py_trees does to a RUNNING child when a higher priority takes over
    assert terminated == [Status.INVALID, "cancel"] and node.feedback_message == "halted"
    node.stop(Status.INVALID)  # not running: no second cancel
    assert terminated == [Status.INVALID, "cancel", Status.INVALID]

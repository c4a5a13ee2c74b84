"""The declarative behaviour-tree layer: YAML -> validated spec -> py_trees, ticked for real with real behaviours."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path
from typing import ClassVar

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from qdgrasp.errors import ConfigError, DriverError, NotFoundError
from qdgrasp.skills.tree import (
    Failure,
    Leaf,
    Port,
    TickLogger,
    build,
    compile_tree,
    load_tree,
    names,
    register,
    registry,
    render,
    replay,
)
from qdgrasp.skills.tree.cli import add_commands
from qdgrasp.skills.tree.codes import register_codes

register_codes(  # the codes this file's trees fail with, registered as a skill would (the registry refuses others)
    {
        "scripted": "TestScript's default failure",
        "no_detection": "a test code: nothing detected",
        "transient": "a test code worth retrying",
        "fatal": "a test code not worth retrying",
        "nope": "a test code",
        "collision": "a test code: the table is in the way",
    },
    __name__,
)

CALLS: Counter = Counter()
EVENTS: list = []


@register("TestScript")
class Script(Leaf):
    """Plays ``results`` one letter per update (S success, F failure, R running); the last letter repeats."""

    inputs: ClassVar = {"results": Port(str, required=True), "code": Port(str, default="scripted")}

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.position = 0

    def update(self) -> Status:
        CALLS[self.name] += 1
        script = self.read("results")
        letter = script[min(self.position, len(script) - 1)]
        self.position += 1
        if letter == "F":
            return self.fail(self.read("code"), f"scripted failure at update {self.position}")
        return Status.SUCCESS if letter == "S" else Status.RUNNING


@register("TestSlow")
class Slow(Leaf):
    """Works ``seconds`` in a thread (reporting progress, honouring cancellation); writes what the work returned."""

    inputs: ClassVar = {"seconds": Port(float, default=0.5)}
    outputs: ClassVar = {"done": Port(str)}

    def initialise(self) -> None:
        self.start_work(self.work, self.read("seconds"))

    @staticmethod
    def work(seconds: float, progress, cancelled) -> str:
        progress("started")
        if cancelled.wait(seconds):
            EVENTS.append("work saw cancel")
            return "cancelled"
        return "finished"

    def update(self) -> Status:
        status = self.work_status()
        if status == Status.SUCCESS:
            self.write("done", self.work_result())
        return status

    def cancel(self) -> None:
        EVENTS.append(("cancel", self.name))


@register("TestRaise")
class Raise(Leaf):
    """Work that raises: a qdgrasp error, a Failure with its own code, or a plain bug."""

    inputs: ClassVar = {"kind": Port(str, required=True)}

    def initialise(self) -> None:
        self.start_work(self.boom, self.read("kind"))

    @staticmethod
    def boom(kind: str) -> None:
        time.sleep(0.01)
        if kind == "driver":
            raise DriverError("arm in reflex mode: clear it on the pendant")
        if kind == "failure":
            raise Failure("no_ik", "no IK solution for any candidate")
        raise ValueError("a bug")

    def update(self) -> Status:
        return self.work_status()


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    CALLS.clear()
    EVENTS.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text).lstrip("\n"))
    return path


def tree_of(tmp_path: Path, body: str, params: dict | None = None, name: str = "t.yaml"):
    root = compile_tree(write(tmp_path, name, body), params)
    return root, py_trees.trees.BehaviourTree(root)


def tick_until_done(tree: py_trees.trees.BehaviourTree, limit: int = 50, pause: float = 0.0) -> list[Status]:
    statuses = []
    for _ in range(limit):
        tree.tick()
        statuses.append(tree.root.status)
        if tree.root.status != Status.RUNNING:
            break
        time.sleep(pause)
    return statuses


def bb(key: str):
    return py_trees.blackboard.Blackboard.get(key)


# ---- composites and decorators -------------------------------------------------------------------------------------


@pytest.mark.parametrize("memory", [True, False])
def test_sequence_memory_resumes_where_reactive_rechecks(tmp_path, memory):
    _, tree = tree_of(
        tmp_path,
        f"""
        tree:
          sequence:
            memory: {str(memory).lower()}
            children:
              - behaviour: TestScript
                name: check
                inputs: {{results: S}}
              - behaviour: TestScript
                name: work
                inputs: {{results: RRS}}
        """,
    )
    assert tick_until_done(tree) == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    assert CALLS["work"] == 3
    # with memory the finished first child is not ticked again while the second runs; reactive re-checks it every tick
    assert CALLS["check"] == (1 if memory else 3)


def test_selector_takes_the_first_success_and_keeps_the_reason_of_the_failure(tmp_path):
    _, tree = tree_of(
        tmp_path,
        """
        tree:
          selector:
            memory: false
            children:
              - behaviour: TestScript
                name: first
                inputs: {results: F, code: no_detection}
              - behaviour: TestScript
                name: second
                inputs: {results: S}
              - behaviour: TestScript
                name: third
                inputs: {results: S}
        """,
    )
    assert tick_until_done(tree) == [Status.SUCCESS]
    assert (CALLS["first"], CALLS["second"], CALLS["third"]) == (1, 1, 0)
    assert bb("/failure")["code"] == "no_detection"


@pytest.mark.parametrize(
    ("policy", "extra", "expected"),
    [
        ("success_on_all", "", [Status.RUNNING, Status.RUNNING, Status.SUCCESS]),
        ("success_on_one", "", [Status.SUCCESS]),
        ("success_on_selected", "selected: [quick]", [Status.SUCCESS]),
    ],
)
def test_parallel_policies(tmp_path, policy, extra, expected):
    _, tree = tree_of(
        tmp_path,
        f"""
        tree:
          parallel:
            policy: {policy}
            {extra}
            children:
              - behaviour: TestScript
                name: quick
                inputs: {{results: S}}
              - behaviour: TestScript
                name: slow
                inputs: {{results: RRS}}
        """,
    )
    assert tick_until_done(tree) == expected


@pytest.mark.parametrize("synchronise", [True, False])
def test_parallel_synchronise_skips_children_that_already_succeeded(tmp_path, synchronise):
    _, tree = tree_of(
        tmp_path,
        f"""
        tree:
          parallel:
            policy: success_on_all
            synchronise: {str(synchronise).lower()}
            children:
              - behaviour: TestScript
                name: quick
                inputs: {{results: S}}
              - behaviour: TestScript
                name: slow
                inputs: {{results: RRS}}
        """,
    )
    assert tick_until_done(tree)[-1] == Status.SUCCESS
    assert CALLS["quick"] == (1 if synchronise else 3)


@pytest.mark.parametrize(
    ("results", "code", "codes", "calls", "final"),
    [
        ("F", "scripted", "", 3, Status.FAILURE),  # every attempt used
        ("FS", "scripted", "", 2, Status.SUCCESS),  # second attempt succeeds
        ("F", "transient", "codes: [transient]", 3, Status.FAILURE),  # a retried code
        ("F", "fatal", "codes: [transient]", 1, Status.FAILURE),  # any other code gives up at once
    ],
)
def test_retry_counts_attempts_and_filters_reason_codes(tmp_path, results, code, codes, calls, final):
    _, tree = tree_of(
        tmp_path,
        f"""
        tree:
          retry:
            attempts: 3
            {codes}
            child:
              behaviour: TestScript
              name: try
              inputs: {{results: {results}, code: {code}}}
        """,
    )
    assert tick_until_done(tree)[-1] == final
    assert CALLS["try"] == calls
    if final == Status.FAILURE:
        assert bb("/failure")["code"] == code  # gave up with the child's reason


def test_timeout_fires_halts_the_child_and_records_the_reason(tmp_path):
    _, tree = tree_of(
        tmp_path,
        """
        tree:
          timeout:
            name: deadline
            seconds: 0.1
            child:
              behaviour: TestSlow
              name: slow
              inputs: {seconds: 5}
        """,
    )
    start = time.monotonic()
    statuses = tick_until_done(tree, limit=100, pause=0.01)
    assert statuses[-1] == Status.FAILURE and statuses[0] == Status.RUNNING
    assert 0.1 <= time.monotonic() - start < 1.0
    assert bb("/failure")["code"] == "timeout" and bb("/failure")["node"] == "deadline"
    assert ("cancel", "slow") in EVENTS
    deadline = time.monotonic() + 2
    while "work saw cancel" not in EVENTS and time.monotonic() < deadline:
        time.sleep(0.01)
    assert "work saw cancel" in EVENTS


def test_inverter(tmp_path):
    _, tree = tree_of(
        tmp_path,
        """
        tree:
          inverter:
            child:
              behaviour: CheckBlackboard
              inputs: {key: "{absent}"}
        """,
    )
    assert tick_until_done(tree) == [Status.SUCCESS]


def test_guard_gates_the_child_and_halts_it_when_the_condition_turns_false(tmp_path):
    root, tree = tree_of(
        tmp_path,
        """
        tree:
          guard:
            name: while_go
            condition: {key: "{go}", equals: true}
            child:
              behaviour: TestSlow
              name: slow
              inputs: {seconds: 5}
        """,
    )
    tree.tick()
    assert root.status == Status.FAILURE and not CALLS
    assert root.children[0].status == Status.INVALID  # never ticked
    assert bb("/failure")["code"] == "guard"
    py_trees.blackboard.Blackboard.set("/go", True)
    tree.tick()
    assert root.status == Status.RUNNING and root.children[0].status == Status.RUNNING
    py_trees.blackboard.Blackboard.set("/go", False)
    tree.tick()
    assert root.status == Status.FAILURE and root.children[0].status == Status.INVALID
    assert ("cancel", "slow") in EVENTS


def test_subtree_params_and_nested_file_subtrees(tmp_path, monkeypatch):
    lib = tmp_path / "lib"
    write(
        lib,
        "label.yaml",
        """
        params:
          text: {type: str, required: true}
          out: {type: key, required: true}
        tree:
          behaviour: SetBlackboard
          inputs: {value: "${text}-labelled"}
          outputs: {key: "${out}"}
        """,
    )
    monkeypatch.setenv("QDGRASP_TREE_PATH", str(lib))
    write(
        tmp_path,
        "fetch.yaml",
        """
        params:
          object: {type: str, required: true}
          tries: {type: int, default: 2}
          result: {type: key, required: true}
        tree:
          sequence:
            memory: true
            children:
              - behaviour: SetBlackboard
                name: note
                inputs: {value: "${tries}"}
                outputs: {key: "{tries_seen}"}
              - subtree: label
                params: {text: "${object}", out: "{labelled}"}
              - behaviour: SetBlackboard
                inputs: {value: "{labelled}"}
                outputs: {key: "${result}"}
        """,
    )
    main = write(
        tmp_path,
        "main.yaml",
        """
        params:
          object: {type: str, required: true}
        tree:
          sequence:
            memory: true
            children:
              - subtree: fetch
                name: first
                params: {object: "${object}", result: "{first_result}"}
              - subtree: fetch
                name: second
                params: {object: spoon, tries: 5, result: "{/second_result}"}
        """,
    )
    spec = load_tree(main, {"object": "mug"})
    assert [n.name for n in spec.walk() if n.kind == "subtree"] == ["first", "first/label", "second", "second/label"]
    tree = py_trees.trees.BehaviourTree(build(spec))
    assert tick_until_done(tree) == [Status.SUCCESS]
    assert bb("/first_result") == "mug-labelled" and bb("/second_result") == "spoon-labelled"
    # relative keys inside an instance are private to it
    assert bb("/first/tries_seen") == 2 and bb("/second/tries_seen") == 5
    assert bb("/first/labelled") == "mug-labelled"


def test_inline_subtree_with_defaults_and_string_params_from_the_command_line(tmp_path):
    path = write(
        tmp_path,
        "t.yaml",
        """
        params:
          pause: {type: float, default: 0.0}
          attempts: {type: int, required: true}
        subtrees:
          settle:
            params:
              seconds: {type: float, default: 0.01}
            tree:
              behaviour: Wait
              inputs: {seconds: "${seconds}"}
        tree:
          retry:
            attempts: "${attempts}"
            child:
              subtree: settle
              params: {seconds: "${pause}"}
        """,
    )
    spec = load_tree(path, {"attempts": "4"})  # strings are parsed by the declared type, as from --param
    assert spec.root.attempts == 4
    assert spec.root.children[0].children[0].inputs == {"seconds": 0.0}


# ---- validation errors ---------------------------------------------------------------------------------------------

ERROR_CASES = {
    "unknown node kind": (
        """
        tree:
          sequence:
            memory: true
            children:
              - frobnicate: {}  # <-
        """,
        "tree.sequence.children[0]",
        "unknown node kind 'frobnicate'",
    ),
    "unknown behaviour": (
        """
        tree:
          behaviour: Frobnicate  # <-
        """,
        "tree.behaviour",
        "unknown behaviour 'Frobnicate'; available: ",
    ),
    "missing required input": (
        """
        tree:
          sequence:
            memory: false
            children:
              - behaviour: Log
                inputs: {message: hi}
              - behaviour: Wait  # <-
        """,
        "tree.sequence.children[1]",
        "missing required input 'seconds' of Wait",
    ),
    "unknown input port": (
        """
        tree:
          behaviour: Wait
          inputs:
            seconds: 1
            secs: 2  # <-
        """,
        "tree.inputs.secs",
        "unknown input port 'secs' of Wait; its inputs: seconds",
    ),
    "unknown output port": (
        """
        tree:
          behaviour: SetBlackboard
          outputs:
            key: "{k}"
            value: "{v}"  # <-
        """,
        "tree.outputs.value",
        "unknown output port 'value' of SetBlackboard ('value' is an input)",
    ),
    "literal type mismatch": (
        """
        tree:
          behaviour: Wait
          inputs:
            seconds: three  # <-
        """,
        "tree.inputs.seconds",
        "expected float; found str 'three'",
    ),
    "retry attempts not an integer": (
        """
        tree:
          retry:
            attempts: "three"  # <-
            child: {behaviour: Log, inputs: {message: hi}}
        """,
        "tree.retry.attempts",
        "expected the number of attempts, an integer >= 1; found str 'three'",
    ),
    "memory not given": (
        """
        tree:
          selector:  # <-
            children:
              - behaviour: Log
                inputs: {message: hi}
        """,
        "tree.selector",
        "missing 'memory'",
    ),
    "bad parallel policy": (
        """
        tree:
          parallel:
            policy: success_on_most  # <-
            children:
              - behaviour: Log
                inputs: {message: hi}
        """,
        "tree.parallel.policy",
        "expected a parallel policy, one of success_on_all, success_on_one, success_on_selected",
    ),
    "unknown selected child": (
        """
        tree:
          parallel:
            policy: success_on_selected
            selected:
              - nobody  # <-
            children:
              - behaviour: Log
                name: somebody
                inputs: {message: hi}
        """,
        "tree.parallel.selected[0]",
        "'nobody' is not the name of a child of this parallel; named children: somebody",
    ),
    "unknown subtree": (
        """
        tree:
          subtree: nowhere  # <-
        """,
        "tree.subtree",
        "unknown subtree 'nowhere'",
    ),
    "missing subtree parameter": (
        """
        subtrees:
          say:
            params:
              text: {type: str, required: true}
            tree: {behaviour: Log, inputs: {message: "${text}"}}
        tree:
          subtree: say  # <-
        """,
        "tree",
        "missing required parameter(s) text of subtree 'say'",
    ),
    "unknown subtree parameter": (
        """
        subtrees:
          say:
            params:
              text: {type: str, default: hi}
            tree: {behaviour: Log, inputs: {message: "${text}"}}
        tree:
          subtree: say
          params:
            txt: hello  # <-
        """,
        "tree.params.txt",
        "unknown parameter 'txt' of subtree 'say'; its parameters: text",
    ),
    "subtree parameter type": (
        """
        subtrees:
          pause:
            params:
              seconds: {type: float, required: true}
            tree: {behaviour: Wait, inputs: {seconds: "${seconds}"}}
        tree:
          subtree: pause
          params:
            seconds: soon  # <-
        """,
        "tree.params.seconds",
        "parameter 'seconds': expected float; found str 'soon'",
    ),
    "undeclared parameter reference": (
        """
        tree:
          behaviour: Log
          inputs:
            message: "${nope}"  # <-
        """,
        "tree.inputs.message",
        "unknown parameter '${nope}'; declared: none",
    ),
    "duplicate node names": (
        """
        tree:
          sequence:
            memory: true
            children:
              - behaviour: Log
                name: say
                inputs: {message: a}
              - behaviour: Log
                name: say  # <-
                inputs: {message: b}
        """,
        "tree.sequence.children[1].name",
        "duplicate node name 'say' (first used at line 6)",
    ),
    "output bound to a literal": (
        """
        tree:
          behaviour: SetBlackboard
          inputs: {value: 1}
          outputs:
            key: 5  # <-
        """,
        "tree.outputs.key",
        "an output is bound to a blackboard key",
    ),
    "invalid key": (
        """
        tree:
          behaviour: Log
          inputs:
            message: "{not a key}"  # <-
        """,
        "tree.inputs.message",
        "invalid blackboard key '{not a key}'",
    ),
    "empty children": (
        """
        tree:
          sequence:
            memory: true
            children: []  # <-
        """,
        "tree.sequence.children",
        "expected a non-empty list of nodes; found list []",
    ),
    "decorator without a child": (
        """
        tree:
          timeout:  # <-
            seconds: 1
        """,
        "tree.timeout",
        "missing 'child': the one node this decorates",
    ),
    "malformed yaml": (
        """
        tree:
          behaviour: Log
          inputs: {message: [a, b}  # <-
        """,
        None,
        "invalid YAML",
    ),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_validation_errors_name_file_line_and_tree_path(tmp_path, case):
    text, field, fragment = ERROR_CASES[case]
    path = write(tmp_path, "bad.yaml", text)
    line = next(i for i, t in enumerate(path.read_text().splitlines(), start=1) if "# <-" in t)
    with pytest.raises(ConfigError) as info:
        load_tree(path)
    err = info.value
    assert (err.file, err.line, err.field) == (str(path), line, field)
    assert f"{path}:{line}: " in str(err)
    if field is not None:
        assert f"field '{field}'" in str(err)
    assert fragment in str(err)


def test_subtree_cycle_across_files(tmp_path):
    write(tmp_path, "a.yaml", "tree:\n  subtree: b\n")
    b = write(tmp_path, "b.yaml", "tree:\n  sequence:\n    memory: true\n    children:\n      - subtree: a\n")
    with pytest.raises(ConfigError) as info:
        load_tree(tmp_path / "a.yaml")
    assert (info.value.file, info.value.line, info.value.field) == (str(b), 5, "tree.sequence.children[0]")
    assert "subtree cycle: a.yaml -> b.yaml -> a.yaml" in str(info.value)


def test_all_problems_are_collected_into_one_error(tmp_path):
    path = write(
        tmp_path,
        "bad.yaml",
        """
        tree:
          sequence:
            children:
              - behaviour: Wait
                inputs: {seconds: slow}
              - behaviour: Nope
        unknown_key: 1
        """,
    )
    with pytest.raises(ConfigError) as info:
        load_tree(path)
    problems = info.value.problems
    assert len(problems) == 4
    assert [p.line for p in problems] == [2, 5, 6, 7]  # sorted by line
    for p in problems:
        assert f"{path}:{p.line}: field '{p.field}'" in str(info.value)


def test_problems_in_unused_subtrees_are_found_too(tmp_path):
    path = write(
        tmp_path,
        "t.yaml",
        """
        subtrees:
          spare:
            tree:
              sequence:
                children: [{behaviour: Log, inputs: {message: x}}]
        tree: {behaviour: Log, inputs: {message: hi}}
        """,
    )
    with pytest.raises(ConfigError, match=r"t.yaml:4: field 'subtrees.spare.tree.sequence': missing 'memory'"):
        load_tree(path)


def test_read_before_write_is_a_warning(tmp_path):
    path = write(
        tmp_path,
        "t.yaml",
        """
        tree:
          sequence:
            memory: true
            children:
              - behaviour: SetBlackboard
                inputs: {value: 1}
                outputs: {key: "{made}"}
              - behaviour: Log
                inputs: {message: "{made}"}
              - behaviour: Log
                name: reader
                inputs: {message: "{from_mission}"}
        """,
    )
    warnings = load_tree(path).warnings
    assert warnings == [
        f"{path}:10: tree.sequence.children[2]: 'reader' reads {{/from_mission}}, which no earlier node writes "
        "and no mission input provides"
    ]
    assert load_tree(path, blackboard=["from_mission"]).warnings == []


def test_unknown_tree_name_lists_what_is_available():
    with pytest.raises(NotFoundError, match="no tree 'no_such_tree'"):
        load_tree("no_such_tree")


# ---- rendering and BehaviorTree.CPP export -------------------------------------------------------------------------

RENDER_TREE = """
    description: pick something
    params:
      object: {type: str, required: true}
    subtrees:
      pause:
        params:
          seconds: {type: float, default: 0.5}
          done: {type: key, default: "{paused}"}
        tree:
          sequence:
            memory: false
            children:
              - behaviour: Wait
                inputs: {seconds: "${seconds}"}
              - behaviour: SetBlackboard
                inputs: {value: true}
                outputs: {key: "${done}"}
    tree:
      sequence:
        name: pick
        memory: true
        children:
          - selector:
              memory: false
              children:
                - behaviour: CheckBlackboard
                  inputs: {key: "{/seen}", exists: true}
                - behaviour: Log
                  inputs: {message: "looking for ${object}"}
          - retry:
              attempts: 3
              codes: [timeout]
              child:
                timeout:
                  seconds: 2.5
                  child:
                    subtree: pause
                    name: rest
                    params: {seconds: 0.25, done: "{/rested}"}
          - guard:
              condition: {key: "{/rested}", equals: true}
              child:
                parallel:
                  policy: success_on_one
                  children:
                    - behaviour: Wait
                      inputs: {seconds: 0.01}
                    - inverter:
                        child: {behaviour: Fail, inputs: {code: nope}}
"""


def test_ascii_and_dot(tmp_path):
    spec = load_tree(write(tmp_path, "pick.yaml", RENDER_TREE), {"object": "mug"})
    text = render.ascii(spec)
    assert text.splitlines()[0].endswith(": pick something")
    assert "{-} pick  sequence, memory" in text
    assert "    [o] selector  selector, reactive" in text
    assert "--> Log  Log  message='looking for mug'" in text
    assert "==> rest  subtree pause  seconds=0.25 done={/rested}" in text
    assert "--> rest/SetBlackboard  SetBlackboard  value=True  key->{/rested}" in text
    graph = render.dot(spec)
    assert graph.startswith('digraph "pick" {') and graph.rstrip().endswith("}")
    nodes = sum(1 for _ in spec.walk())
    assert graph.count(" -> ") == nodes - 1
    assert 'shape=octagon, fillcolor="cyan"' in graph


def test_export_xml_is_behaviortree_cpp_v4(tmp_path):
    spec = load_tree(write(tmp_path, "pick.yaml", RENDER_TREE), {"object": "mug"})
    root = ET.fromstring(render.export_xml(spec))
    assert root.tag == "root" and root.get("BTCPP_format") == "4" and root.get("main_tree_to_execute") == "pick"
    trees = {bt.get("ID"): bt for bt in root.findall("BehaviorTree")}
    assert list(trees) == ["pick", "pause"]
    assert all(len(list(bt)) == 1 for bt in trees.values())  # exactly one root element each
    main = trees["pick"][0]
    assert main.tag == "Sequence" and main.get("name") == "pick"  # memory: true == BT.CPP Sequence
    assert [c.tag for c in main] == ["ReactiveFallback", "RetryUntilSuccessful", "ReactiveSequence"]
    assert main.find("ReactiveFallback/Condition").attrib == {
        "ID": "CheckBlackboard",
        "name": "CheckBlackboard",
        "key": "{@seen}",
        "exists": "true",
    }
    assert main.find("ReactiveFallback/Action").get("message") == "looking for {object}"
    retry = main.find("RetryUntilSuccessful")
    assert retry.get("num_attempts") == "3" and retry.find("Timeout").get("msec") == "2500"
    sub = retry.find("Timeout/SubTree")
    assert sub.attrib == {"ID": "pause", "name": "rest", "seconds": "0.25", "done": "{@rested}"}
    guard = main.find("ReactiveSequence")  # guard: condition re-checked every tick, then the child
    assert [c.tag for c in guard] == ["Condition", "Parallel"]
    assert guard[1].get("success_count") == "1" and guard[1].get("failure_count") == "1"
    assert guard[1].find("Inverter/Action").get("ID") == "Fail"
    pause = trees["pause"][0]
    assert pause.tag == "ReactiveSequence"
    assert pause.find("Action[@ID='Wait']").get("seconds") == "{seconds}"
    assert pause.find("Action[@ID='SetBlackboard']").get("key") == "{done}"
    models = root.find("TreeNodesModel")
    wait = models.find("Action[@ID='Wait']")
    assert wait.find("input_port").attrib == {"name": "seconds", "type": "float"}
    assert models.find("Action[@ID='SetBlackboard']/output_port").get("name") == "key"
    assert models.find("Condition[@ID='CheckBlackboard']") is not None
    ports = {p.get("name"): p.tag for p in models.find("SubTree[@ID='pause']")}
    assert ports == {"seconds": "input_port", "done": "inout_port"}


# ---- the tick log --------------------------------------------------------------------------------------------------


@register("TestArray")
class ArrayWriter(Leaf):
    """Writes a small array once, so the log shows a JSON-safe value."""

    outputs: ClassVar = {"pose": Port(np.ndarray, required=True)}

    def update(self) -> Status:
        self.write("pose", np.array([1 / 3, 2.0, np.pi]))
        return Status.SUCCESS


def test_tick_log_round_trips_and_replay_shows_changes(tmp_path):
    _, tree = tree_of(
        tmp_path,
        """
        tree:
          sequence:
            memory: true
            children:
              - behaviour: TestArray
                outputs: {pose: "{pose}"}
              - behaviour: TestScript
                name: work
                inputs: {results: RRRS}
              - behaviour: SetBlackboard
                inputs: {value: {obj: lambda}}
                outputs: {key: "{done}"}
        """,
    )
    log = tmp_path / "run.jsonl"
    with TickLogger(log).attach(tree):
        tick_until_done(tree)
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["tick"] for r in records] == [1, 2, 3, 4]
    assert [r["root"] for r in records] == ["RUNNING", "RUNNING", "RUNNING", "SUCCESS"]
    assert records[0]["blackboard"] == {"/pose": [0.3333, 2.0, 3.1416]}
    assert records[1]["blackboard"] == {} and records[2]["blackboard"] == {}
    assert records[3]["blackboard"] == {"/done": {"obj": "lambda"}}
    first = {n["name"]: n for n in records[0]["nodes"]}
    assert first["TestArray"]["status"] == "SUCCESS" and first["work"]["status"] == "RUNNING"
    assert "SetBlackboard" not in first  # not visited on the first tick
    assert [n["name"] for n in records[1]["nodes"]] == ["t", "work"]  # memory: the finished child is skipped
    text = replay(log)
    assert text.splitlines()[0].startswith("tick 1  +0.000 s  root RUNNING")
    assert "/pose = [0.3333, 2.0, 3.1416]" in text
    assert "... ticks 2-3: no change" in text  # nothing changed while work ran
    tick4 = text[text.index("tick 4") :]
    assert "work" in tick4 and "SUCCESS" in tick4 and '/done = {"obj": "lambda"}' in tick4
    assert "TestArray" not in tick4  # unchanged nodes are not repeated


def test_replay_rejects_a_line_that_is_not_a_tick(tmp_path):
    log = tmp_path / "bad.jsonl"
    log.write_text('{"tick": 1, "nodes": []}\nnot json\n')
    with pytest.raises(ConfigError, match=r"bad.jsonl:2: not a tick record"):
        replay(log)


# ---- Leaf: non-blocking work, halts, failure reasons ---------------------------------------------------------------


def test_work_never_blocks_the_tick(tmp_path):
    root, tree = tree_of(
        tmp_path,
        """
        tree:
          behaviour: TestSlow
          inputs: {seconds: 0.5}
          outputs: {done: "{result}"}
        """,
    )
    start, statuses, slowest, feedback = time.monotonic(), [], 0.0, set()
    while time.monotonic() - start < 3:
        t0 = time.monotonic()
        tree.tick()
        slowest = max(slowest, time.monotonic() - t0)
        statuses.append(root.status)
        feedback.add(root.feedback_message)
        if root.status != Status.RUNNING:
            break
        time.sleep(0.02)
    assert slowest < 0.05
    assert statuses[0] == Status.RUNNING and statuses[-1] == Status.SUCCESS and len(statuses) > 10
    assert time.monotonic() - start >= 0.5
    assert "started" in feedback  # progress from the worker became feedback
    assert bb("/result") == "finished"


def test_halt_calls_cancel_and_abandons_the_work(tmp_path):
    root, tree = tree_of(
        tmp_path,
        """
        tree:
          sequence:
            memory: true
            children:
              - behaviour: TestSlow
                name: move
                inputs: {seconds: 5}
        """,
    )
    tree.tick()
    assert root.status == Status.RUNNING
    root.stop(Status.INVALID)  # the executive aborts the mission
    move = root.children[0]
    assert move.status == Status.INVALID and move.feedback_message == "halted"
    assert EVENTS[0] == ("cancel", "move")
    deadline = time.monotonic() + 2
    while "work saw cancel" not in EVENTS and time.monotonic() < deadline:
        time.sleep(0.01)
    assert "work saw cancel" in EVENTS
    root.stop(Status.INVALID)  # stopping what is not running cancels nothing
    assert EVENTS.count(("cancel", "move")) == 1


def test_fail_records_the_reason_on_the_blackboard(tmp_path):
    root, tree = tree_of(
        tmp_path,
        """
        tree:
          sequence:
            memory: true
            children:
              - inverter:
                  child:
                    behaviour: Fail
                    name: first
                    inputs: {code: no_ik, message: no reachable grasp}
              - behaviour: Fail
                name: second
                inputs: {code: collision, message: the table is in the way}
        """,
    )
    tree.tick()
    assert root.status == Status.FAILURE
    assert bb("/failure") == {"node": "second", "code": "collision", "message": "the table is in the way"}
    assert [f["code"] for f in bb("/failures")] == ["no_ik", "collision"]
    assert root.children[1].feedback_message == "collision: the table is in the way"


@pytest.mark.parametrize(
    ("kind", "code", "message"),
    [
        ("driver", "error", "arm in reflex mode: clear it on the pendant"),
        ("failure", "no_ik", "no IK solution for any candidate"),
        ("bug", "error", "ValueError: a bug"),
    ],
)
def test_exceptions_in_work_become_failures(tmp_path, kind, code, message):
    _, tree = tree_of(tmp_path, f"tree:\n  behaviour: TestRaise\n  inputs: {{kind: {kind}}}\n")
    assert tick_until_done(tree, pause=0.01)[-1] == Status.FAILURE
    assert bb("/failure") == {"node": "t", "code": code, "message": message}  # a file's root is named after it


def test_missing_input_at_tick_time_fails_with_its_reason(tmp_path):
    root, tree = tree_of(tmp_path, 'tree:\n  behaviour: Log\n  inputs: {message: "{never_written}"}\n')
    tree.tick()
    assert root.status == Status.FAILURE
    assert bb("/failure")["code"] == "missing_input" and "{/never_written}" in bb("/failure")["message"]
    py_trees.blackboard.Blackboard.set("/never_written", "now it is")
    tree.tick()
    assert root.status == Status.SUCCESS and root.feedback_message == "now it is"


def test_leaf_built_in_python_checks_its_bindings():
    wait = registry.get("Wait")("pause", {"seconds": 1})
    assert wait.read("seconds") == 1.0 and isinstance(wait.read("seconds"), float)
    with pytest.raises(ValueError, match="needs port"):
        registry.get("Wait")("pause", {})
    with pytest.raises(TypeError, match="expected float; found str"):
        registry.get("Wait")("pause", {"seconds": "soon"})


# ---- registry ------------------------------------------------------------------------------------------------------


def test_registry_builtins_and_unknown_names():
    assert {"Wait", "SetBlackboard", "CheckBlackboard", "Fail", "Log", "TestScript"} <= set(names())
    with pytest.raises(NotFoundError, match=r"unknown behaviour 'Grasp'; available: .*Wait"):
        registry.get("Grasp")
    with pytest.raises(ConfigError, match="registered twice"):

        @register("Wait")
        class OtherWait(Leaf):
            def update(self) -> Status:
                return Status.SUCCESS


def test_entry_point_behaviours_load_lazily(tmp_path, monkeypatch):
    (tmp_path / "ep_behaviours.py").write_text(
        "from py_trees.common import Status\n"
        "from qdgrasp.skills.tree import Leaf\n"
        "class Hello(Leaf):\n"
        "    def update(self):\n"
        "        return Status.SUCCESS\n"
    )
    dist = tmp_path / "ep_behaviours-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-behaviours\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[qdgrasp.behaviours]\nHello = ep_behaviours:Hello\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry._entry_points.cache_clear()
    try:
        assert "Hello" in names() and "ep_behaviours" not in sys.modules  # listed without importing
        assert registry.get("Hello").__module__ == "ep_behaviours"
        _, tree = tree_of(tmp_path, "tree: {behaviour: Hello}\n")
        assert tick_until_done(tree) == [Status.SUCCESS]
    finally:
        registry._classes.pop("Hello", None)
        sys.modules.pop("ep_behaviours", None)
        registry._entry_points.cache_clear()


# ---- command line --------------------------------------------------------------------------------------------------


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="qdgrasp")
    add_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_validate_render_export_replay(tmp_path, capsys):
    path = write(tmp_path, "pick.yaml", RENDER_TREE)
    assert run_cli(["tree", "validate", str(path), "--param", "object=mug"]) == 0
    assert f"{path}: valid" in capsys.readouterr().out
    assert run_cli(["tree", "render", str(path), "--param", "object=mug"]) == 0
    assert "{-} pick  sequence, memory" in capsys.readouterr().out
    assert run_cli(["tree", "render", str(path), "--format", "dot", "--param", "object=mug"]) == 0
    assert capsys.readouterr().out.startswith('digraph "pick"')
    out = tmp_path / "pick.xml"
    assert run_cli(["tree", "export-xml", str(path), "--param", "object=mug", "--out", str(out)]) == 0
    assert ET.parse(out).getroot().get("BTCPP_format") == "4"
    with pytest.raises(ConfigError, match="missing required parameter 'object'"):
        run_cli(["tree", "validate", str(path)])
    with pytest.raises(ConfigError, match="--param expects KEY=VALUE"):
        run_cli(["tree", "validate", str(path), "--param", "object"])
    log = tmp_path / "run.jsonl"
    log.write_text(json.dumps({"tick": 1, "time": 0.0, "root": "SUCCESS", "nodes": [], "blackboard": {"/x": 1}}))
    assert run_cli(["replay", str(log)]) == 0
    assert "/x = 1" in capsys.readouterr().out

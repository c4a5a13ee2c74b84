"""`qdgrasp tree export-xml` round-tripped through py_trees' own BehaviorTree.CPP XML parser.

The exported XML is parsed by ``py_trees.parsers.behaviour_tree_xml`` and the tree it builds is compared, node by
node, with the one ``build`` makes from the same YAML: the same kinds in the same order, the same memory, attempts
and durations, and every leaf port on the same blackboard key (py_trees resolves BT.CPP's subtree remapping
itself) or with the same literal.

What py_trees' parser (2.6) lacks, and what the test does about it:

- the explicit leaf form ``<Action ID="Detect" .../>`` (only the compact ``<Detect .../>``, equivalent in BT.CPP 4):
  the test rewrites the one into the other;
- ``ReactiveSequence``, ``ReactiveFallback``, ``RetryUntilSuccessful`` and BT.CPP's ``Timeout msec``: it takes
  node classes for them (py_trees' Sequence/Selector with memory off, a decorator whose count or duration is an
  input port, as in BT.CPP); Sequence, Fallback, Parallel, Inverter, SubTree and the key remapping are its own;
- ``Parallel``'s ``success_count`` (it reads its own ``policy`` attribute): the policy is not compared;
- BT.CPP's root-blackboard keys ``{@key}`` (it reads ``@key`` as a name): mapped back to ``/key`` when comparing.

Leaves are stand-ins declaring exactly the ports of the registered behaviour, so an exported attribute that is
not a port of its behaviour fails the parse.
"""

from __future__ import annotations

import re
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import py_trees
import pytest
from py_trees.parsers.behaviour_tree_xml import parse_behaviour_tree_xml
from py_trees.ports import PortInformation, PortsMixin

from qdgrasp.skills.tree import build, load_tree, registry
from qdgrasp.skills.tree import decorators as ours
from qdgrasp.skills.tree.ports import Key
from qdgrasp.skills.tree.render import _xml_value, export_xml

ROOT = Path(__file__).resolve().parents[1]

ALL_KINDS = """
    params:
      object: {type: str, default: mug}
      tries: {type: int, default: 3}
    subtrees:
      look:
        params:
          target: {type: str, required: true}
          out: {type: key, required: true}
        tree:
          sequence:
            memory: false
            children:
              - behaviour: SetBlackboard
                inputs: {value: "${target}"}
                outputs: {key: "{seen}"}
              - behaviour: SetBlackboard
                inputs: {value: "{seen}"}
                outputs: {key: "${out}"}
    tree:
      sequence:
        name: main
        memory: true
        children:
          - subtree: look
            name: first
            params: {target: "${object}", out: "{where}"}
          - retry:
              name: again
              attempts: "${tries}"
              codes: [check_failed]
              child:
                selector:
                  memory: false
                  children:
                    - behaviour: CheckBlackboard
                      inputs: {key: "{where}", equals: mug}
                    - timeout:
                        seconds: 1.5
                        child: {behaviour: Wait, inputs: {seconds: 0.25}}
          - parallel:
              policy: success_on_all
              children:
                - inverter:
                    child: {behaviour: Fail, inputs: {message: no}}
                - guard:
                    condition: {key: "{/flag}", exists: true}
                    child: {behaviour: Log, inputs: {message: "{where}"}}
          - selector:
              memory: true
              children:
                - subtree: look
                  name: second
                  params: {target: cup, out: "{/global}"}
"""


def _leaf(behaviour: str) -> type:
    """A py_trees node with exactly the ports of a registered behaviour (literals arrive as text)."""
    cls = registry.get(behaviour)

    def init(self, name, behaviour_class_name=None):
        PortsMixin.__init__(self, name=name, behaviour_class_name=behaviour_class_name)

    return type(
        behaviour,
        (PortsMixin, py_trees.behaviour.Behaviour),
        {
            "INPUT_PORTS": {p: PortInformation(data_type=str, required=False) for p in cls.inputs},
            "OUTPUT_PORTS": {p: PortInformation(data_type=object, required=False) for p in cls.outputs},
            "__init__": init,
            "update": lambda self: py_trees.common.Status.SUCCESS,  # parsed, compared, never ticked
        },
        register=False,
    )


def _composite(tag: str, base: type) -> type:
    def init(self, name, children, behaviour_class_name=None):
        PortsMixin.__init__(self, name=name, memory=False, children=children, behaviour_class_name=behaviour_class_name)

    return type(tag, (PortsMixin, base), {"INPUT_PORTS": {}, "OUTPUT_PORTS": {}, "__init__": init}, register=False)


def _decorator(tag: str, base: type, port: str, **fixed) -> type:
    def init(self, name, child, behaviour_class_name=None):
        PortsMixin.__init__(self, name=name, child=child, behaviour_class_name=behaviour_class_name, **fixed)

    ports = {port: PortInformation(data_type=str, required=True)}
    return type(tag, (PortsMixin, base), {"INPUT_PORTS": ports, "OUTPUT_PORTS": {}, "__init__": init}, register=False)


def _node_registry() -> dict:
    return {
        **{name: _leaf(name) for name in registry.names()},
        "ReactiveSequence": _composite("ReactiveSequence", py_trees.composites.Sequence),
        "ReactiveFallback": _composite("ReactiveFallback", py_trees.composites.Selector),
        "RetryUntilSuccessful": _decorator(
            "RetryUntilSuccessful", py_trees.decorators.Retry, "num_attempts", num_failures=1
        ),
        "Timeout": _decorator("Timeout", py_trees.decorators.Timeout, "msec"),
    }


def compact(xml: str, folder: Path) -> Path:
    """The XML with its leaves in BT.CPP's compact form (``<Action ID="Wait"/>`` -> ``<Wait/>``), as a file."""
    root = ET.fromstring(xml)
    for bt in root.findall("BehaviorTree"):
        for element in bt.iter():
            if element.tag in ("Action", "Condition"):
                element.tag = element.attrib.pop("ID")
    path = folder / "tree.xml"
    ET.ElementTree(root).write(path, encoding="unicode")
    return path


def parse_export(spec, folder: Path) -> py_trees.behaviour.Behaviour:
    xml = export_xml(spec)
    main = ET.fromstring(xml).find(f"TreeNodesModel/SubTree[@ID='{spec.id}']")
    given = {p.get("name"): p.get("default") for p in main if p.get("default") is not None}  # the main tree's ports
    return parse_behaviour_tree_xml(str(compact(xml, folder)), node_registry=_node_registry(), input_mappings=given)


def _port(node: PortsMixin, port: str) -> str:
    """What a parsed leaf's port holds: ``key:/path`` for a blackboard key, the literal's text otherwise."""
    key = node._get_blackboard_key(port)
    if key.endswith("__const"):  # not get_input(): a port named "exists" reads the blackboard client's method
        return str(py_trees.blackboard.Blackboard.get(key))
    return "key:" + re.sub(r"/@", "/", key)


def _ours(value) -> str:
    return f"key:{value.path}" if isinstance(value, Key) else _xml_value(value)


def compare(mine: py_trees.behaviour.Behaviour, theirs: py_trees.behaviour.Behaviour, where: str = "") -> int:
    """Assert the two trees match (see the module docstring); return the number of nodes compared."""
    if isinstance(mine, ours.Subtree):  # py_trees inlines a subtree: its body takes the SubTree's place
        return compare(mine.children[0], theirs, where)
    at = f"{where}/{mine.name}"
    if isinstance(mine, ours.Guard):  # a ReactiveSequence of the condition and the child
        assert type(theirs).__name__ == "ReactiveSequence" and len(theirs.children) == 2, at
        condition = theirs.children[0]
        assert type(condition).__name__ == "CheckBlackboard", at
        assert _port(condition, "key") == f"key:{mine.test.key.path}", at
        assert _port(condition, mine.test.op) == _xml_value(mine.test.value), at
        return 2 + compare(mine.decorated, theirs.children[1], at)
    if isinstance(mine, py_trees.composites.Composite):
        if isinstance(mine, py_trees.composites.Sequence | py_trees.composites.Selector):
            assert isinstance(theirs, type(mine)) and theirs.memory == mine.memory, at
        else:
            assert isinstance(theirs, py_trees.composites.Parallel), at
        assert len(theirs.children) == len(mine.children), at
        return 1 + sum(compare(a, b, at) for a, b in zip(mine.children, theirs.children, strict=True))
    if isinstance(mine, py_trees.decorators.Decorator):
        if isinstance(mine, ours.Retry):
            assert type(theirs).__name__ == "RetryUntilSuccessful", at
            assert _port(theirs, "num_attempts") == str(mine.num_failures), at
        elif isinstance(mine, ours.Timeout):
            assert type(theirs).__name__ == "Timeout", at
            assert _port(theirs, "msec") == str(round(mine.duration * 1000)), at
        else:
            assert type(theirs) is py_trees.decorators.Inverter and type(mine) is py_trees.decorators.Inverter, at
        return 1 + compare(mine.decorated, theirs.decorated, at)
    assert type(theirs).__name__ == mine.kind(), at
    for port, value in mine.bindings.items():
        assert _port(theirs, port) == _ours(value), f"{at}: port {port}"
    return 1


@pytest.fixture(autouse=True)
def clean():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def test_every_node_kind_round_trips_through_py_trees_xml_parser(tmp_path):
    path = tmp_path / "kinds.yaml"
    path.write_text(textwrap.dedent(ALL_KINDS))
    spec = load_tree(path, {"tries": 4})
    assert compare(build(spec), parse_export(spec, tmp_path)) == 19


@pytest.mark.parametrize("name", ["grasp", "pick_and_place"])
def test_the_shipped_trees_round_trip_through_py_trees_xml_parser(tmp_path, name):
    params = {"object": "mustard"} | ({"place": [0.45, 0.25, 0.0]} if name == "pick_and_place" else {})
    spec = load_tree(ROOT / "trees" / f"{name}.yaml", params)
    assert compare(build(spec), parse_export(spec, tmp_path)) > 15


def test_an_exported_attribute_that_is_not_a_port_fails_the_parse(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text("tree: {behaviour: Wait, inputs: {seconds: 0.5}}\n")
    spec = load_tree(path)
    registry_without_seconds = _node_registry()
    registry_without_seconds["Wait"] = _leaf("Log")  # a leaf declaring other ports
    with pytest.raises(Exception, match="seconds"):
        parse_behaviour_tree_xml(str(compact(export_xml(spec), tmp_path)), node_registry=registry_without_seconds)

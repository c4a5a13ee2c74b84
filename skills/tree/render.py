"""Drawing and exporting a TreeSpec: ``ascii`` (terminal), ``dot`` (Graphviz text) and ``export_xml``
(BehaviorTree.CPP v4, for Groot2).

Composite semantics map to BehaviorTree.CPP as follows (checked against BT.CPP 4's sources):

====================================  ===========================  ===========================================
qdgrasp / py_trees                    BehaviorTree.CPP 4           why
====================================  ===========================  ===========================================
sequence, memory: true                ``Sequence``                 both resume at the RUNNING child and start
                                                                   over after a FAILURE (``SequenceWithMemory``
                                                                   would resume at the failed child: not ours)
sequence, memory: false               ``ReactiveSequence``         both re-tick every child from the first
selector, memory: true                ``Fallback``                 resume at the RUNNING child
selector, memory: false               ``ReactiveFallback``         re-tick higher priorities every tick
parallel                              ``Parallel``                 success_count = all / 1 / len(selected),
                                                                   failure_count = 1 (py_trees fails on any)
retry attempts: N                     ``RetryUntilSuccessful``     num_attempts = N (``codes``: a comment)
timeout seconds: S                    ``Timeout``                  msec = 1000 S
inverter                              ``Inverter``
guard (eternal guard)                 ``ReactiveSequence`` of a    the condition is re-checked every tick and
                                      ``CheckBlackboard``          halts the child when false: same semantics
                                      Condition and the child
subtree                               ``SubTree`` + its own        params become SubTree ports; key params
                                      ``BehaviorTree``             remap the caller's keys
====================================  ===========================  ===========================================

Keys: a relative ``{key}`` stays ``{key}`` (BT.CPP subtrees have their own blackboard, like our instance
namespaces); an absolute ``{/a/b}`` becomes ``{@a/b}`` (BT.CPP's root blackboard); ``${param}`` becomes ``{param}``.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import numpy as np

from qdgrasp.skills.tree import registry
from qdgrasp.skills.tree.ports import Key, Port
from qdgrasp.skills.tree.spec import (
    Action,
    Guard,
    Inverter,
    Node,
    Parallel,
    Param,
    Retry,
    Selector,
    Sequence,
    Subtree,
    Timeout,
    TreeSpec,
)
from qdgrasp.skills.tree.substitute import PARAM_RE

# ---- text ----------------------------------------------------------------------------------------------------------


def _show(value: Any) -> str:
    if isinstance(value, Key | Param):
        return str(value)
    if isinstance(value, np.ndarray):
        return repr(value.tolist())
    return repr(value)


def _codes(codes: list[str] | Param) -> str:
    return ", ".join(codes) if isinstance(codes, list) else str(codes)


def summary(node: Node) -> str:
    """What a node does, in a few words (shared by ascii and dot)."""
    match node:
        case Sequence() | Selector():
            return f"{node.kind}, {'memory' if node.memory else 'reactive'}"
        case Parallel():
            sync = ", synchronised" if node.synchronise else ""
            chosen = f" [{', '.join(node.selected)}]" if node.selected else ""
            return f"parallel {node.policy}{chosen}{sync}"
        case Retry():
            on = f" on {_codes(node.codes)}" if node.codes else ""
            return f"retry {node.attempts} attempts{on}"
        case Timeout():
            return f"timeout {node.seconds} s"
        case Inverter():
            return "inverter"
        case Guard():
            return f"guard: {node.condition}"
        case Subtree():
            params = " ".join(f"{k}={_show(v)}" for k, v in node.params.items())
            return f"subtree {node.ref}" + (f"  {params}" if params else "")
        case Action():
            ins = [f"{k}={_show(v)}" for k, v in node.inputs.items()]
            outs = [f"{k}->{_show(v)}" for k, v in node.outputs.items()]
            return "  ".join([node.behaviour, *ins, *outs])
    return node.kind


_SYMBOLS = {"sequence": ("[-]", "{-}"), "selector": ("[o]", "{o}")}


def _symbol(node: Node) -> str:
    if isinstance(node, Sequence | Selector):
        return _SYMBOLS[node.kind][node.memory]
    if isinstance(node, Parallel):
        return "/_/"
    if isinstance(node, Action):
        return "-->"
    if isinstance(node, Subtree):
        return "==>"
    return "-^-"


def ascii(tree: TreeSpec) -> str:  # shadows the builtin inside this module only
    """The tree as indented text: symbol (py_trees' own), name, what the node does and its bindings."""
    head = f"{tree.id}  ({tree.file})" + (f": {tree.description.splitlines()[0]}" if tree.description else "")
    lines = [head]

    def visit(node: Node, depth: int) -> None:
        lines.append(f"{'    ' * depth}{_symbol(node)} {node.name}  {summary(node)}")
        for child in node.children:
            visit(child, depth + 1)

    visit(tree.root, 0)
    return "\n".join(lines)


_DOT_STYLE = {
    "sequence": 'shape=box, fillcolor="orange"',
    "selector": 'shape=octagon, fillcolor="cyan"',
    "parallel": 'shape=parallelogram, fillcolor="gold"',
    "behaviour": 'shape=ellipse, fillcolor="gray90"',
    "subtree": 'shape=folder, fillcolor="lightblue"',
}


def _dot_text(text: str) -> str:
    return text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def dot(tree: TreeSpec) -> str:
    """Graphviz dot text of the tree (render with ``dot -Tsvg``); colours follow py_trees' dot graphs."""
    out = [
        f'digraph "{_dot_text(tree.id)}" {{',
        '  graph [rankdir=TB, ordering=out, fontname="Helvetica"];',
        '  node [fontname="Helvetica", fontsize=11, style=filled];',
        "  edge [arrowhead=none];",
    ]
    ids: dict[int, str] = {}
    for node in tree.walk():
        ids[id(node)] = f"n{len(ids)}"
        style = _DOT_STYLE.get(node.kind, 'shape=ellipse, fillcolor="ghostwhite"')
        label = _dot_text(f"{node.name}\n{summary(node)}")
        out.append(f'  {ids[id(node)]} [label="{label}", {style}];')
    for node in tree.walk():
        for child in node.children:
            out.append(f"  {ids[id(node)]} -> {ids[id(child)]};")
    out.append("}")
    return "\n".join(out) + "\n"


# ---- BehaviorTree.CPP v4 XML ---------------------------------------------------------------------------------------


def _xml_value(value: Any) -> str:
    if isinstance(value, Key):
        return "{@" + value.path[1:] + "}" if value.path.startswith("/") else "{" + value.path + "}"
    if isinstance(value, Param):
        return "{" + value.name + "}"
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return ""
    if isinstance(value, str):
        return PARAM_RE.sub(r"{\1}", value)
    if isinstance(value, list | tuple | np.ndarray):
        return ";".join(_xml_value(v) for v in list(value))  # BT.CPP's convention for vectors
    if isinstance(value, dict):
        return json.dumps(value, default=str)
    return str(value)


def _comment(parent: ET.Element, text: str) -> None:
    parent.append(ET.Comment(" " + text.replace("--", "- -") + " "))


@dataclass(frozen=True)
class Uid:
    """An element of the monitor XML: its ``_uid`` and the py_trees node whose status it shows (by name). A guard
    is drawn as two elements: the ``ReactiveSequence`` (the guard itself) and its ``CheckBlackboard`` condition
    (``part="condition"``), whose status follows from the guard's and its child's."""

    uid: int
    name: str
    part: str = ""


class _Exporter:
    """``monitor=False``: one ``BehaviorTree`` per definition (templates). ``monitor=True``: BT.CPP's
    ``WriteTreeToXML(tree, add_metadata=true)`` form: one ``BehaviorTree`` per subtree *instance* (``_fullpath``),
    every element numbered ``_uid`` 1, 2, ... in depth-first order, as BT.CPP numbers the nodes it creates."""

    def __init__(self, tree: TreeSpec, monitor: bool = False):
        self.tree = tree
        self.behaviours: set[str] = set()
        self.subtrees: list[str] = []
        self.monitor = monitor
        self.uids: list[Uid] = []
        self.prefix = ""  # the instance path of the subtree being written, "pick/" (monitor form)
        self.root = ET.Element("root", {"BTCPP_format": "4", "main_tree_to_execute": tree.id})

    def numbered(self, element: ET.Element, node: Node, part: str = "") -> ET.Element:
        if self.monitor:
            self.uids.append(Uid(len(self.uids) + 1, self.prefix + node.name, part))
            element.set("_uid", str(len(self.uids)))
        return element

    def body(self, tree_id: str, fullpath: str | None = None) -> None:
        template = self.tree.templates[tree_id]
        bt = ET.SubElement(self.root, "BehaviorTree", {"ID": tree_id})
        if fullpath is not None:
            bt.set("_fullpath", fullpath)
        if template.description:
            _comment(bt, template.description.splitlines()[0])
        if template.root is not None:
            saved, self.prefix = self.prefix, (fullpath + "/" if fullpath else "")
            self.element(bt, template.root)
            self.prefix = saved

    def element(self, parent: ET.Element, node: Node) -> None:
        attrs = {"name": node.name}
        match node:
            case Sequence():
                tag = "Sequence" if node.memory else "ReactiveSequence"
            case Selector():
                tag = "Fallback" if node.memory else "ReactiveFallback"
            case Parallel():
                tag = "Parallel"
                count = {"success_on_all": len(node.children), "success_on_one": 1}.get(node.policy, len(node.selected))
                attrs |= {"success_count": str(count), "failure_count": "1"}
                if node.policy == "success_on_selected":
                    _comment(parent, f"py_trees success_on_selected: succeeds when {', '.join(node.selected)} succeed")
                if not node.synchronise and node.policy != "success_on_one":
                    _comment(parent, "py_trees synchronise: false re-ticks children that already succeeded")
            case Retry():
                tag = "RetryUntilSuccessful"
                attrs["num_attempts"] = _xml_value(node.attempts)
                if node.codes:
                    _comment(parent, f"retries only failures with reason code {_codes(node.codes)}")
            case Timeout():
                tag = "Timeout"
                if isinstance(node.seconds, Param):
                    attrs["msec"] = _xml_value(node.seconds)
                    _comment(parent, f"parameter '{node.seconds.name}' is in seconds")
                else:
                    attrs["msec"] = str(round(node.seconds * 1000))
            case Inverter():
                tag = "Inverter"
            case Guard():
                element = self.numbered(ET.SubElement(parent, "ReactiveSequence", attrs), node)
                _comment(element, "guard: the condition is re-checked every tick and halts the child when false")
                test = {"key": _xml_value(node.condition.key), node.condition.op: _xml_value(node.condition.value)}
                condition = {"ID": "CheckBlackboard", "name": f"{node.name}_condition", **test}
                self.numbered(ET.SubElement(element, "Condition", condition), node, "condition")
                self.behaviours.add("CheckBlackboard")
                for child in node.children:
                    self.element(element, child)
                return
            case Subtree():
                attrs = {"ID": node.tree_id, "name": node.name}
                defaults = {  # written out: BT.CPP versions differ on model defaults (a key default is local)
                    d.name: d.default
                    for d in self.tree.templates[node.tree_id].params.values()
                    if d.default is not None and d.type != "key"
                }
                attrs |= {k: _xml_value(v) for k, v in {**defaults, **node.params}.items()}
                element = self.numbered(ET.SubElement(parent, "SubTree", attrs), node)
                if node.tree_id not in self.subtrees:
                    self.subtrees.append(node.tree_id)
                if self.monitor:  # the instance's body, numbered right after its SubTree node (as BT.CPP does)
                    element.set("_fullpath", self.prefix + node.name)
                    self.body(node.tree_id, self.prefix + node.name)
                return
            case Action():
                cls = registry.get(node.behaviour)
                self.behaviours.add(node.behaviour)
                attrs = {"ID": node.behaviour, "name": node.name}
                attrs |= {k: _xml_value(v) for k, v in {**node.inputs, **node.outputs}.items()}
                self.numbered(ET.SubElement(parent, cls.category, attrs), node)
                return
            case _:
                raise TypeError(f"cannot export a {type(node).__name__}")
        element = self.numbered(ET.SubElement(parent, tag, attrs), node)
        for child in node.children:
            self.element(element, child)

    def document(self) -> ET.Element:
        order = [self.tree.id]
        if self.monitor:
            self.body(self.tree.id, "")
        else:
            for tree_id in order:  # grows as subtrees are found
                self.body(tree_id)
                order += [t for t in self.subtrees if t not in order]
        models = ET.SubElement(self.root, "TreeNodesModel")
        for name in sorted(self.behaviours):
            cls = registry.get(name)
            model = ET.SubElement(models, cls.category, {"ID": name})
            for direction, ports in (("input_port", cls.inputs), ("output_port", cls.outputs)):
                for port, spec in ports.items():
                    _port(model, direction, port, spec)
        for tree_id in [*order, *(t for t in self.subtrees if t not in order)]:  # the main tree too: its
            given = self.tree.params if tree_id == self.tree.id else {}  # parameters' defaults, as it was loaded
            model = ET.SubElement(models, "SubTree", {"ID": tree_id})
            for decl in self.tree.templates[tree_id].params.values():
                attrs = {"name": decl.name, "type": decl.type}
                default = given.get(decl.name, decl.default)
                if default is not None:
                    attrs["default"] = _xml_value(default)
                if decl.doc:
                    attrs["description"] = decl.doc
                ET.SubElement(model, "inout_port" if decl.type == "key" else "input_port", attrs)
        return self.root


def _port(model: ET.Element, direction: str, name: str, spec: Port) -> None:
    attrs = {"name": name, "type": spec.type_name}
    if spec.default is not None:
        attrs["default"] = _xml_value(spec.default)
    element = ET.SubElement(model, direction, attrs)
    if spec.doc:
        element.text = spec.doc


def _text(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def export_xml(tree: TreeSpec) -> str:
    """BehaviorTree.CPP v4 XML of the tree and every subtree it uses, with a TreeNodesModel, for Groot2."""
    return _text(_Exporter(tree).document())


def monitor_xml(tree: TreeSpec) -> tuple[str, list[Uid]]:
    """The XML a BT.CPP ``Groot2Publisher`` serves (and a ``.btlog`` holds): the instance tree, subtrees expanded,
    every element with a ``_uid``; and what each uid shows. Uids are 1..n depth first over the expanded tree (a
    subtree's body right after its ``SubTree`` node), the order in which BT.CPP creates and numbers nodes."""
    exporter = _Exporter(tree, monitor=True)
    root = exporter.document()
    if len(exporter.uids) > 0xFFFF:
        raise ValueError(f"{tree.file}: {len(exporter.uids)} nodes; BT.CPP's uids are 16 bits")
    return _text(root), exporter.uids

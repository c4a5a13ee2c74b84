"""The validated form of a tree file: one dataclass per node kind, plus the tree as a whole.

``parse.load_tree`` produces it from YAML, ``compile.build`` turns it into py_trees behaviours, and ``render`` draws
and exports it. A spec is plain data: building it needs no robot, so it can be checked, drawn and diffed offline.

Subtrees exist twice: *instances* (in ``TreeSpec.root``: parameters substituted, keys absolute, names qualified
with the instance path, ``pick/detect``) and *templates* (in ``TreeSpec.templates``: one per definition, parameters
left as ``Param`` markers and keys relative, which is what the BehaviorTree.CPP export shows).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from qdgrasp.skills.tree.ports import Key


@dataclass(frozen=True)
class Param:
    """A subtree parameter left unsubstituted (templates only)."""

    name: str

    def __str__(self) -> str:
        return "${" + self.name + "}"


@dataclass(frozen=True)
class Where:
    """Where a node is written: file, line and its path in the file (``tree.sequence.children[2]``)."""

    file: str
    line: int | None
    path: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.path}"


def values_equal(a: Any, b: Any) -> bool:
    """Equality that also works for numpy arrays (element-wise, same shape)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        try:
            return bool(np.array_equal(np.asarray(a), np.asarray(b)))
        except (TypeError, ValueError):
            return False
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class Condition:
    """A blackboard test: ``op`` is "exists" (value: bool), "equals" or "not_equals" (value: the expected value)."""

    key: Key
    op: str
    value: Any

    def holds(self, present: bool, value: Any = None) -> bool:
        if self.op == "exists":
            return present == bool(self.value)
        if not present:
            return False
        same = values_equal(value, self.value)
        return same if self.op == "equals" else not same

    def __str__(self) -> str:
        if self.op == "exists":
            return f"{self.key} {'exists' if self.value else 'is absent'}"
        return f"{self.key} {'==' if self.op == 'equals' else '!='} {self.value!r}"


@dataclass(eq=False, kw_only=True)
class Node:
    """A node of the tree; ``name`` is unique in the tree (qualified by subtree instance: ``pick/detect``)."""

    kind: ClassVar[str] = ""
    name: str
    where: Where
    explicit_name: bool = False
    children: list[Node] = field(default_factory=list)

    def walk(self) -> Iterator[Node]:
        """This node and its descendants, depth first, in tick order."""
        yield self
        for child in self.children:
            yield from child.walk()

    def reads(self) -> set[str]:
        """Blackboard keys this node needs present before it runs (for the read-before-write warnings)."""
        return set()

    def writes(self) -> set[str]:
        return set()


@dataclass(eq=False, kw_only=True)
class Sequence(Node):
    kind: ClassVar[str] = "sequence"
    memory: bool


@dataclass(eq=False, kw_only=True)
class Selector(Node):
    kind: ClassVar[str] = "selector"
    memory: bool


@dataclass(eq=False, kw_only=True)
class Parallel(Node):
    kind: ClassVar[str] = "parallel"
    policy: str  # success_on_all | success_on_one | success_on_selected
    synchronise: bool
    selected: list[str] = field(default_factory=list)  # names of children (success_on_selected)


@dataclass(eq=False, kw_only=True)
class Retry(Node):
    kind: ClassVar[str] = "retry"
    attempts: int | Param
    codes: list[str] | Param | None = None  # failure codes worth another attempt; None: any failure


@dataclass(eq=False, kw_only=True)
class Timeout(Node):
    kind: ClassVar[str] = "timeout"
    seconds: float | Param


@dataclass(eq=False, kw_only=True)
class Inverter(Node):
    kind: ClassVar[str] = "inverter"


@dataclass(eq=False, kw_only=True)
class Guard(Node):
    kind: ClassVar[str] = "guard"
    condition: Condition

    def reads(self) -> set[str]:
        return set() if self.condition.op == "exists" else {self.condition.key.path}


@dataclass(eq=False, kw_only=True)
class Action(Node):
    """A leaf: a registered behaviour with its port bindings (Key or literal)."""

    kind: ClassVar[str] = "behaviour"
    behaviour: str
    inputs: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)
    required_inputs: frozenset[str] = frozenset()

    def reads(self) -> set[str]:
        return {b.path for p, b in self.inputs.items() if isinstance(b, Key) and p in self.required_inputs}

    def writes(self) -> set[str]:
        return {b.path for b in self.outputs.values() if isinstance(b, Key)}


@dataclass(eq=False, kw_only=True)
class Subtree(Node):
    """A use of another tree; in an instance, ``children`` holds its expanded body."""

    kind: ClassVar[str] = "subtree"
    ref: str  # as written: a subtree name or file name
    tree_id: str  # the definition's id (unique in the spec; the BehaviorTree ID of the XML export)
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ParamDecl:
    """A declared tree parameter: ``type`` is one of str, int, float, bool, list, dict, any, key."""

    name: str
    type: str
    required: bool
    default: Any = None
    doc: str = ""


@dataclass(eq=False)
class Template:
    """A definition (a tree file, or a named subtree inside one) with its body as a template."""

    id: str
    file: str
    description: str
    params: dict[str, ParamDecl]
    root: Node | None


@dataclass(eq=False)
class TreeSpec:
    """A loaded, validated tree: ``root`` is ready to build; ``warnings`` are doubts that do not stop it."""

    id: str
    file: Path
    description: str
    params: dict[str, Any]
    root: Node
    templates: dict[str, Template]  # by id, the main tree first
    warnings: list[str] = field(default_factory=list)

    def walk(self) -> Iterator[Node]:
        return self.root.walk()

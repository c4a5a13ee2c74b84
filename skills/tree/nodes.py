"""The shapes of a tree file, as pydantic models: which keys a node kind has and what kind of thing each holds.

A shape is structure only: values that ``${param}`` substitution may still change (port bindings, attempts,
seconds, codes, a condition's key and value, subtree parameters) are ``Any`` here and checked once substituted.
``shape(data)`` validates one node and says what is wrong in the loader's words, located by the path into the file
(``sequence.children``); ``shape_tree`` shapes a definition's whole body, once, for every parse of it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

from qdgrasp.skills.tree.ports import describe
from qdgrasp.yamlio import STRICT, Loc, _data_loc

POLICIES = ("success_on_all", "success_on_one", "success_on_selected")
PARAM_TYPE_NAMES = ("str", "int", "float", "bool", "list", "dict", "any", "key")
CONDITION_OPS = ("exists", "equals", "not_equals")
NAME = "a non-empty node name without '/'"
NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")  # of a subtree
ORDER = ("description", "params", "subtrees", "tree", "type", "required", "default", "doc", "behaviour", "subtree")
ORDER += ("name", "memory", "policy", "selected", "synchronise", "attempts", "codes", "seconds", "condition", "child")
ORDER += ("children", "inputs", "outputs", "key", *CONDITION_OPS)


class Shape(BaseModel):
    """A mapping of the file with known keys. ``UNKNOWN`` words an unknown key; ``MISSING`` a missing one."""

    model_config = ConfigDict(**STRICT, defer_build=True)  # built when first used: importing stays light
    UNKNOWN: ClassVar[str] = "unknown key '{key}'; expected: {keys}"
    MISSING: ClassVar[dict[str, str]] = {}
    WHAT: ClassVar[str] = "a mapping"  # what the whole shape is, when something else is found

    @classmethod
    def keys(cls) -> str:
        """The keys, in the order the docs write them."""
        return ", ".join(sorted(cls.model_fields, key=lambda k: ORDER.index(k) if k in ORDER else len(ORDER)))


# ---- files and parameters ------------------------------------------------------------------------------------------


class ParamShape(Shape):
    WHAT = "{type: ..., required: ..., default: ..., doc: ...}"
    type: Literal[PARAM_TYPE_NAMES] = Field(description=f"a parameter type, one of {', '.join(PARAM_TYPE_NAMES)}")
    required: bool | None = Field(None, description="true or false")
    default: Any = None
    doc: Any = None

    @model_validator(mode="after")
    def _required_or_default(self) -> ParamShape:
        if self.required and "default" in self.model_fields_set:
            raise PydanticCustomError(
                "default", "a required parameter has no default (drop one of the two)", {"field": "default"}
            )
        return self


class SubtreeShape(Shape):
    UNKNOWN = "unknown key '{key}' of a subtree; expected: {keys}"
    MISSING = {"tree": "the root node of the tree"}
    description: str | None = Field(None, description="text")
    params: dict[str, Any] | None = Field(None, description="a mapping of parameter names to {type: ..., default: ...}")
    tree: Any = Field(description="the root node of the tree")

    @field_validator("tree")
    @classmethod
    def _given(cls, tree: Any) -> Any:
        if tree is None:
            raise PydanticCustomError("no_tree", "expected the root node of the tree under 'tree:'; found no value")
        return tree


class FileShape(SubtreeShape):
    UNKNOWN = "unknown top-level key '{key}'; expected: {keys}"
    subtrees: dict[str, Any] | None = Field(None, description="a mapping of subtree names to subtrees")


# ---- nodes ---------------------------------------------------------------------------------------------------------


class Settings(Shape):
    """The settings of a control node (``sequence: {memory: true, children: [...]}``)."""

    KIND: ClassVar[str] = ""
    name: str | None = Field(None, description=NAME)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.UNKNOWN = f"unknown setting '{{key}}' of {cls.KIND}; expected: {{keys}}"


def _one_node(child: Any) -> Any:
    if isinstance(child, list):
        raise PydanticCustomError("a_list", "expected one node (wrap several in a sequence); found a list")
    if child is None:
        raise PydanticCustomError("no_child", "missing 'child': the one node this decorates")
    return child


class Composite(Settings):
    MISSING = {"children": "a list of nodes"}
    children: list[Any] = Field(min_length=1, description="a non-empty list of nodes")


def _memory(kind: str, resume: str) -> str:
    return (
        f"a {kind} must say memory: true (resume at {resume}) or memory: false (reactive: re-tick earlier children "
        "every tick)"
    )


class SequenceSettings(Composite):
    KIND = "sequence"
    MISSING = {**Composite.MISSING, "memory": _memory("sequence", "the running child")}
    memory: bool = Field(description="true or false")


class SelectorSettings(Composite):
    KIND = "selector"
    MISSING = {**Composite.MISSING, "memory": _memory("selector", "the running choice")}
    memory: bool = Field(description="true or false")


class ParallelSettings(Composite):
    KIND = "parallel"
    policy: Literal[POLICIES] = Field(description=f"a parallel policy, one of {', '.join(POLICIES)}")
    selected: list[str] | None = Field(None, description="a non-empty list of child names")
    synchronise: bool | None = Field(None, description="true or false")


class Decorator(Settings):
    MISSING = {"child": "the one node this decorates"}
    child: Any = Field(description="one node")
    _child = field_validator("child")(_one_node)


class RetrySettings(Decorator):
    KIND = "retry"
    MISSING = {**Decorator.MISSING, "attempts": "the number of attempts, an integer >= 1"}
    attempts: Any
    codes: Any = None


class TimeoutSettings(Decorator):
    KIND = "timeout"
    MISSING = {**Decorator.MISSING, "seconds": "a duration in seconds, > 0"}
    seconds: Any


class InverterSettings(Decorator):
    KIND = "inverter"


class ConditionShape(Shape):
    UNKNOWN = "unknown key '{key}' of a condition; expected: {keys}"
    key: Any = None
    exists: Any = None
    equals: Any = None
    not_equals: Any = None

    @model_validator(mode="after")
    def _one_test(self) -> ConditionShape:
        ops = self.ops()
        if len(ops) != 1:
            raise PydanticCustomError(
                "one_test",
                "a condition tests one thing: exactly one of {ops}; found {found}",
                {"ops": ", ".join(CONDITION_OPS), "found": ", ".join(ops) or "none"},
            )
        return self

    def ops(self) -> list[str]:
        return [op for op in CONDITION_OPS if op in self.model_fields_set]


class GuardSettings(Decorator):
    KIND = "guard"
    MISSING = {**Decorator.MISSING, "condition": "{key: '{name}', exists: true | equals: V | not_equals: V}"}
    condition: ConditionShape = Field(
        description="'condition': {key: '{name}', exists: true | equals: V | not_equals: V}"
    )


class Behaviour(Shape):
    UNKNOWN = "unknown key '{key}' of a behaviour node; expected: {keys}"
    behaviour: str = Field(description="a behaviour name")
    name: str | None = Field(None, description=NAME)
    inputs: dict[str, Any] | None = Field(None, description="a mapping of port names to bindings")
    outputs: dict[str, Any] | None = Field(None, description="a mapping of port names to bindings")


class SubtreeUse(Shape):
    UNKNOWN = "unknown key '{key}' of a subtree node; expected: {keys}"
    subtree: str = Field(min_length=1, description="the name of a subtree or tree file")
    name: str | None = Field(None, description=NAME)
    params: dict[str, Any] | None = Field(None, description="a mapping of parameter names to values")


SETTINGS: dict[str, type[Settings]] = {
    s.KIND: s
    for s in (
        SequenceSettings,
        SelectorSettings,
        ParallelSettings,
        RetrySettings,
        TimeoutSettings,
        InverterSettings,
        GuardSettings,
    )
}
LEAVES: dict[str, type[Shape]] = {"behaviour": Behaviour, "subtree": SubtreeUse}
KINDS = (*SETTINGS, *LEAVES)


# ---- validating ----------------------------------------------------------------------------------------------------


NEXT_TO = "unexpected key '{key}' next to '{kind}': the settings of a {kind} go inside it ({kind}: {{{key}: ...}})"
CUSTOM = ("no_tree", "a_list", "no_child", "one_test", "default")  # our own sentences (PydanticCustomError)
Problems = list[tuple[Loc, str]]


def validate(model: type[Shape], data: Any, problems: Problems, loc: Loc = ()) -> Any:
    """``model`` of ``data``, or None with what is wrong appended to ``problems`` as ``(loc, message)``."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        seen: set[Loc] = set()
        for error in exc.errors(include_url=False):
            at, message = _problem(model, data, error)
            if at not in seen:  # the branches of a union fail together: one message per place
                seen.add(at)
                problems.append(((*loc, *at), message))
        return None


def _problem(model: type[Shape], data: Any, error: Any) -> tuple[Loc, str]:
    kind = error["type"]
    at = _data_loc(data, error["loc"], kind == "missing")
    if kind in CUSTOM:
        return (*at, *([error["ctx"]["field"]] if "field" in error.get("ctx", {}) else [])), error["msg"]
    if kind == "extra_forbidden":
        owner = _model_at(model, at[:-1])
        return at, owner.UNKNOWN.format(key=at[-1], keys=owner.keys())
    if kind == "missing":
        owner, name = _model_at(model, at[:-1]), at[-1]
        return at[:-1], f"missing '{name}': {owner.MISSING.get(name) or owner.model_fields[name].description}"
    at, what = _field(model, at)  # a wrong type: said of the field that holds it
    found = data
    for part in at:
        found = found[part]
    return at, f"expected {what}; found {describe(found)}"


def _model_at(model: type[Shape], at: Loc) -> type[Shape]:
    """The model of the mapping at ``at`` (nested models followed by their field names)."""
    for part in at:
        info = model.model_fields.get(part) if isinstance(part, str) else None
        if info is None or not (isinstance(info.annotation, type) and issubclass(info.annotation, Shape)):
            break
        model = info.annotation
    return model


def _field(model: type[Shape], at: Loc) -> tuple[Loc, str]:
    """The deepest field along ``at`` and what it expects."""
    found: tuple[Loc, str] = ((), model.WHAT)
    for i, part in enumerate(at):
        info = model.model_fields.get(part) if isinstance(part, str) else None
        if info is None:
            break
        found = (at[: i + 1], info.description or "a value")
        if not (isinstance(info.annotation, type) and issubclass(info.annotation, Shape)):
            break
        model = info.annotation
    return found


def shape(data: Any, problems: Problems, loc: Loc) -> tuple[str, Any] | None:
    """``(kind, shape)`` of one node (a control node's shape is its settings), or None when it is malformed."""
    if not isinstance(data, dict):
        problems.append((loc, f"expected a node: a mapping with one of {', '.join(KINDS)}; found {describe(data)}"))
        return None
    kinds = [k for k in data if k in KINDS]
    if not kinds:
        found = ", ".join(f"'{k}'" for k in data) or "an empty mapping"
        problems.append((loc, f"unknown node kind {found}; expected one of: {', '.join(KINDS)}"))
        return None
    if len(kinds) > 1:
        problems.append((loc, f"a node has one kind; found {' and '.join(kinds)} (nest one inside the other)"))
        return None
    kind = kinds[0]
    if kind in LEAVES:
        node = validate(LEAVES[kind], data, problems, loc)
        return None if node is None else (kind, node)
    extra = [(*loc, key) for key in data if key != kind]
    problems += [(at, NEXT_TO.format(key=at[-1], kind=kind)) for at in extra]
    settings = {} if data[kind] is None else data[kind]
    if not isinstance(settings, dict):
        what = f"the {kind}'s settings ({SETTINGS[kind].keys()}) as a mapping"
        problems.append(((*loc, kind), f"expected {what}; found {describe(settings)}"))
        return None
    node = validate(SETTINGS[kind], settings, problems, (*loc, kind))
    return None if node is None or extra else (kind, node)


# ---- a definition's body -------------------------------------------------------------------------------------------


@dataclass(eq=False)
class Shaped:
    """One node of a definition, shaped (``nodes.shape``), with its location and its children shaped too.

    ``shape`` None: the node is malformed (reported); its children are kept to be checked.
    """

    kind: str
    shape: Any
    loc: Loc
    children: list[Shaped] = field(default_factory=list)

    def values(self) -> Iterator[tuple[Loc, Any]]:
        """``(location, raw value)`` of every value of this node that substitution may change."""
        s, at = self.shape, (*self.loc, self.kind)
        if s is None:  # malformed: only its children are bound
            return
        if self.kind == "behaviour":
            for section in ("inputs", "outputs"):
                for port, value in (getattr(s, section) or {}).items():
                    yield (*self.loc, section, port), value
        elif self.kind == "subtree":
            for name, value in (s.params or {}).items():
                yield (*self.loc, "params", name), value
        elif self.kind == "retry":
            yield (*at, "attempts"), s.attempts
            yield (*at, "codes"), s.codes
        elif self.kind == "timeout":
            yield (*at, "seconds"), s.seconds
        elif self.kind == "guard":
            yield (*at, "condition", "key"), s.condition.key
            for op in s.condition.ops():
                yield (*at, "condition", op), getattr(s.condition, op)


def shape_tree(data: Any, loc: Loc, problems: Problems) -> Shaped | None:
    """The shaped nodes of a definition's body; malformed nodes are reported and left out."""
    found = shape(data, problems, loc)
    if found is None:  # a malformed node's children are still checked (every problem is reported at once)
        kept = [shape_tree(child, at, problems) for child, at in _raw_children(data, loc)]
        kept = [c for c in kept if c is not None]
        return Shaped("", None, loc, kept) if kept else None
    kind, settings = found
    node = Shaped(kind, settings, loc)
    if isinstance(settings, Composite):
        items = [shape_tree(c, (*loc, kind, "children", i), problems) for i, c in enumerate(settings.children)]
        node.children = [c for c in items if c is not None]
    elif isinstance(settings, Decorator):
        child = shape_tree(settings.child, (*loc, kind, "child"), problems)
        node.children = [child] if child is not None else []
    return node


def _raw_children(data: Any, loc: Loc) -> Iterator[tuple[Any, Loc]]:
    """The children of a malformed node, as far as they can be found."""
    if not isinstance(data, dict):
        return
    for kind, st in [(k, v) for k, v in data.items() if k in SETTINGS and isinstance(v, dict)][:1]:
        if isinstance(st.get("children"), list):
            yield from ((c, (*loc, kind, "children", i)) for i, c in enumerate(st["children"]))
        elif isinstance(st.get("child"), dict):
            yield st["child"], (*loc, kind, "child")

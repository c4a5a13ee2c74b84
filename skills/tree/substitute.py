"""Parameter substitution: one pass over a definition's shaped nodes that replaces ``${param}`` in every value.

A whole-string reference keeps the value's type (``"${seconds}"`` -> 0.5), a partial one becomes text
(``"no ${object} in view"``). In a template (no values) a whole reference becomes a ``Param``, shown as written.
The values are returned by location, for the binding pass to read; a bad reference is reported there and its value
is ``BAD``.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from qdgrasp.skills.tree import nodes
from qdgrasp.skills.tree.spec import Param
from qdgrasp.yamlio import Loc

PARAM_RE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
BAD = object()  # a value already reported as a problem


@dataclass(eq=False)
class Shaped:
    """One node of a definition, shaped (``nodes.shape``), with its location and its children shaped too.

    ``shape`` None: the node is malformed (reported); its children are kept to be checked.
    """

    kind: str
    shape: Any
    loc: Loc
    children: list[Shaped] = field(default_factory=list)

    def walk(self) -> Iterator[Shaped]:
        yield self
        for child in self.children:
            yield from child.walk()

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


def shape_tree(data: Any, loc: Loc, problems: nodes.Problems) -> Shaped | None:
    """The shaped nodes of a definition's body; malformed nodes are reported and left out."""
    found = nodes.shape(data, problems, loc)
    if found is None:  # a malformed node's children are still checked (every problem is reported at once)
        kept = [shape_tree(child, at, problems) for child, at in _raw_children(data, loc)]
        kept = [c for c in kept if c is not None]
        return Shaped("", None, loc, kept) if kept else None
    kind, shape = found
    node = Shaped(kind, shape, loc)
    if isinstance(shape, nodes.Composite):
        items = [shape_tree(c, (*loc, kind, "children", i), problems) for i, c in enumerate(shape.children)]
        node.children = [c for c in items if c is not None]
    elif isinstance(shape, nodes.Decorator):
        child = shape_tree(shape.child, (*loc, kind, "child"), problems)
        node.children = [child] if child is not None else []
    return node


def _raw_children(data: Any, loc: Loc) -> Iterator[tuple[Any, Loc]]:
    settings = (
        [(k, v) for k, v in data.items() if k in nodes.SETTINGS and isinstance(v, dict)]
        if isinstance(data, dict)
        else []
    )
    for kind, st in settings[:1]:
        if isinstance(st.get("children"), list):
            yield from ((c, (*loc, kind, "children", i)) for i, c in enumerate(st["children"]))
        elif isinstance(st.get("child"), dict):
            yield st["child"], (*loc, kind, "child")


def substitute(
    root: Shaped,
    declared: Mapping[str, Any],
    values: Mapping[str, Any] | None,
    report: Callable[[Loc, str], None],
) -> dict[Loc, Any]:
    """Every value of the tree under ``root`` with its parameters substituted (``values`` None: a template)."""
    out: dict[Loc, Any] = {}
    for node in root.walk():
        for loc, raw in node.values():
            out[loc] = sub(raw, loc, declared, values, report)
    return out


def sub(
    value: Any,
    loc: Loc,
    declared: Mapping[str, Any],
    values: Mapping[str, Any] | None,
    report: Callable[[Loc, str], None],
) -> Any:
    """``value`` with ``${param}`` substituted, recursively through lists and mappings; BAD when reported."""
    if isinstance(value, str):
        names = PARAM_RE.findall(value)
        if not names:
            if "${" in value:
                report(loc, f"malformed parameter reference in {value!r}: write ${{name}}")
                return BAD
            return value
        unknown = [n for n in names if n not in declared]
        if unknown:
            report(
                loc,
                f"unknown parameter '${{{unknown[0]}}}'; declared: {', '.join(declared) or 'none'} "
                "(declare it under params:)",
            )
            return BAD
        whole = PARAM_RE.fullmatch(value)
        if values is None:
            return Param(whole.group(1)) if whole else value
        if whole:
            return values[whole.group(1)]
        return PARAM_RE.sub(lambda m: _as_text(values[m.group(1)]), value)
    if isinstance(value, list):
        items = [sub(v, (*loc, i), declared, values, report) for i, v in enumerate(value)]
        return BAD if any(v is BAD for v in items) else items
    if isinstance(value, dict):
        entries = {k: sub(v, (*loc, k), declared, values, report) for k, v in value.items()}
        return BAD if any(v is BAD for v in entries.values()) else entries
    return value


def _as_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)

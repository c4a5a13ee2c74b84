"""Parameter substitution: one pass over a definition's shaped nodes that replaces ``${param}`` in every value.

A whole-string reference keeps the value's type (``"${seconds}"`` -> 0.5), a partial one becomes text
(``"no ${object} in view"``). In a template (no values) a whole reference becomes a ``Param``, shown as written.
The values are returned by location, for the binding pass to read; a bad reference is reported there and its value
is ``BAD``.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import Any

from qdgrasp.skills.tree.nodes import Shaped
from qdgrasp.skills.tree.spec import Param
from qdgrasp.yamlio import Loc

PARAM_RE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
BAD = object()  # a value already reported as a problem


def substitute(
    root: Shaped,
    declared: Mapping[str, Any],
    values: Mapping[str, Any] | None,
    report: Callable[[Loc, str], None],
) -> dict[Loc, Any]:
    """Every value of the tree under ``root`` with its parameters substituted (``values`` None: a template)."""
    out: dict[Loc, Any] = {}
    todo = [root]
    while todo:
        node = todo.pop()
        for loc, raw in node.values():
            out[loc] = sub(raw, loc, declared, values, report)
        todo += node.children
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

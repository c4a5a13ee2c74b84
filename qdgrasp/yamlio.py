"""YAML loading that remembers where every value came from, so errors can name the file and the line.

``load_yaml`` returns plain Python data plus a ``LineMap``; ``validate`` runs a pydantic model over the data and turns
a ``ValidationError`` into a ``ConfigError`` naming file, line, field, what was expected and what was found.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from qdgrasp.errors import ConfigError

Loc = tuple[str | int, ...]
M = TypeVar("M", bound=BaseModel)


class LineMap:
    """Maps a path into the document (keys and list indices) to the 1-based line it starts on."""

    def __init__(self, file: str, lines: dict[Loc, int]):
        self.file = file
        self._lines = lines

    def line(self, loc: Sequence[str | int]) -> int | None:
        """Line of the deepest known prefix of ``loc`` (pydantic locations may go deeper than the YAML)."""
        loc = tuple(loc)
        while loc not in self._lines and loc:
            loc = loc[:-1]
        return self._lines.get(loc)

    def error(self, loc: Sequence[str | int], message: str) -> ConfigError:
        return ConfigError(message, file=self.file, line=self.line(loc), field=dotted(loc))

    def problems(self, problems: Sequence[tuple[Sequence[str | int], str]]) -> ConfigError:
        """One error for several ``(loc, message)`` problems: located at the first, listing every other one."""
        (loc, message), *others = problems
        if others:
            message += f"\n({len(others)} more problem(s))\n" + "\n".join(f"  {self.error(*o)}" for o in others)
        return self.error(loc, message)


def dotted(loc: Sequence[str | int]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _walk(node: yaml.Node, loc: Loc, lines: dict[Loc, int]) -> None:
    lines[loc] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            k = key.value if isinstance(key, yaml.ScalarNode) else str(key)
            lines[(*loc, k)] = key.start_mark.line + 1
            _walk(value, (*loc, k), lines)
            lines[(*loc, k)] = key.start_mark.line + 1  # the key's line, not the value's
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _walk(item, (*loc, i), lines)


def load_yaml(path: Path) -> tuple[Any, LineMap]:
    """Parse ``path``; a syntax error becomes a ConfigError with the line the parser stopped at."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read the file ({exc.strerror})", file=str(path)) from exc
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        context = ""
        if exc.context and exc.context_mark is not None and exc.context_mark is not mark:
            context = f" ({exc.context} started at line {exc.context_mark.line + 1})"
        raise ConfigError(
            f"invalid YAML: {exc.problem or exc.context}{context}", file=str(path), line=mark.line + 1 if mark else None
        ) from exc
    lines: dict[Loc, int] = {}
    if node is not None:
        _walk(node, (), lines)
    return data, LineMap(str(path), lines)


def validate(model: type[M], data: Any, lines: LineMap, context: dict | None = None) -> M:
    """Validate ``data`` against ``model``; the error is located at the first problem and lists every other one,
    each with its own line and field (a typo in one key must not hide a missing one)."""
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        raise lines.problems([_problem(e) for e in exc.errors(include_url=False)]) from None


def _problem(error: dict) -> tuple[Loc, str]:
    """Where a pydantic error is, and what it says in our words."""
    loc = tuple(p for p in error["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    found = error.get("input")
    if error["type"] == "missing":
        return loc, "required field is missing"
    if error["type"] == "extra_forbidden":
        return loc, f"unknown field (not in the schema); found: {_show(found)}"
    return loc, f"expected: {error['msg'][0].lower()}{error['msg'][1:]}; found: {_show(found)}"


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."

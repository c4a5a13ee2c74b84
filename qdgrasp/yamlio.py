"""The one YAML loader of qdgrasp: strict, bounded, and remembering where every value came from.

Every configuration file (platform, tree, mission, object) is read by ``load_yaml``, which returns plain Python data
plus a ``LineMap``; ``validate`` runs a pydantic model over the data and turns a ``ValidationError`` into a
``ConfigError`` naming file, line, field, what was expected and what was found.

Strict, because a file that means something other than what it says can switch a safety check off:

- UTF-8 only; duplicate keys are an error naming both lines; merge keys (``<<``) and tags other than the plain ones
  (str, int, float, bool, null, seq, map) are refused.
- Scalars resolve as in the YAML 1.2 core schema: ``1:30`` (YAML 1.1 sexagesimal, 90), ``yes``/``on`` (1.1
  booleans), ``0101`` (1.1 octal) and dates stay strings or decimal numbers; only ``true``/``false`` are booleans.

Bounded, because a few hundred bytes of aliases describe gigabytes (a "billion laughs"): the file size, the nesting
depth and the number of nodes *after* alias expansion are capped (``MAX_BYTES``, ``MAX_DEPTH``, ``MAX_NODES``), and a
recursive alias (``x: &x [*x]``) is refused. The counts are computed on the composed node graph, where an alias is a
shared node, so checking a bomb costs as much as reading it; the line map is built on the same graph without
following aliases again.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError
from yaml.composer import Composer
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import BaseResolver
from yaml.scanner import Scanner

from qdgrasp.errors import ConfigError

Loc = tuple[str | int, ...]
M = TypeVar("M", bound=BaseModel)

MAX_BYTES = 1 << 20  # a configuration file is a few kB; 1 MiB leaves room for generated ones
MAX_DEPTH = 100  # nesting levels (the deepest shipped file, trees/grasp.yaml, has 17)
MAX_NODES = 100_000  # scalars, sequences and mappings counted after alias expansion (shipped files: < 400)

_TAG = "tag:yaml.org,2002:"
_INT = re.compile(r"[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+")
_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?|[-+]?\.(inf|Inf|INF)|\.(nan|NaN|NAN)")
_BOOL = {"true": True, "True": True, "TRUE": True, "false": False, "False": False, "FALSE": False}
_NULL = ("", "~", "null", "Null", "NULL")


class _Resolver(BaseResolver):
    """YAML 1.2 core schema: the only implicit types are null, bool, int and float; everything else is a string."""


for _tag, _regexp, _first in (
    ("bool", r"true|True|TRUE|false|False|FALSE", "tTfF"),
    ("int", _INT.pattern, "-+0123456789"),
    ("float", _FLOAT.pattern, "-+0123456789."),
    ("null", r"~|null|Null|NULL|", ["~", "n", "N", ""]),
):
    _Resolver.add_implicit_resolver(_TAG + _tag, re.compile(rf"(?:{_regexp})\Z"), list(_first))


class _Constructor(SafeConstructor):
    """Plain data only; numbers and booleans parsed by the core-schema rules even when tagged explicitly."""

    yaml_constructors: ClassVar[dict] = {}  # only the tags registered below

    def construct_yaml_int(self, node: ScalarNode) -> int:
        text = self.construct_scalar(node)
        if not _INT.fullmatch(text):
            raise ConstructorError(None, None, f"expected an integer; found {text!r}", node.start_mark)
        try:
            return int(text[2:], 8 if text[1] == "o" else 16) if text[:2] in ("0o", "0x") else int(text, 10)
        except ValueError:  # more digits than Python converts (sys.get_int_max_str_digits)
            raise ConstructorError(None, None, f"integer too long ({len(text)} digits)", node.start_mark) from None

    def construct_yaml_float(self, node: ScalarNode) -> float:
        text = self.construct_scalar(node)
        if not _FLOAT.fullmatch(text):
            raise ConstructorError(None, None, f"expected a number; found {text!r}", node.start_mark)
        lower = text.lower()
        return (
            float(lower.replace(".inf", "inf").replace(".nan", "nan"))
            if "inf" in lower or "nan" in lower
            else float(text)
        )

    def construct_yaml_bool(self, node: ScalarNode) -> bool:
        text = self.construct_scalar(node)
        if text not in _BOOL:
            raise ConstructorError(None, None, f"expected true or false; found {text!r}", node.start_mark)
        return _BOOL[text]

    def construct_yaml_null(self, node: ScalarNode) -> None:
        text = self.construct_scalar(node)
        if text not in _NULL:
            raise ConstructorError(None, None, f"expected null; found {text!r}", node.start_mark)
        return None

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict:
        # keys were checked by _check_keys (plain scalars, no duplicates, no merge keys): no flattening here
        return {self.construct_object(k, deep=deep): self.construct_object(v, deep=deep) for k, v in node.value}

    def construct_unsupported(self, node: Node) -> None:
        raise ConstructorError(
            None, None, f"unsupported tag {node.tag!r} (only plain YAML data: no binary, dates, sets)", node.start_mark
        )


for _tag, _method in (
    ("null", _Constructor.construct_yaml_null),
    ("bool", _Constructor.construct_yaml_bool),
    ("int", _Constructor.construct_yaml_int),
    ("float", _Constructor.construct_yaml_float),
    ("str", SafeConstructor.construct_yaml_str),
    ("seq", SafeConstructor.construct_yaml_seq),
    ("map", SafeConstructor.construct_yaml_map),
):
    _Constructor.add_constructor(_TAG + _tag, _method)
_Constructor.add_constructor(None, _Constructor.construct_unsupported)


class _Composer(Composer):
    """PyYAML's composer, refusing recursive aliases and nesting deeper than ``MAX_DEPTH`` as it goes."""

    def compose_document(self) -> Node:
        self._open: list[str | None] = []  # anchors of the collections being composed, outermost first
        return super().compose_document()

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) and event.anchor in self._open:
            raise yaml.composer.ComposerError(
                None, None, f"recursive alias *{event.anchor}: it refers to a node that contains it", event.start_mark
            )
        if len(self._open) >= MAX_DEPTH:
            raise yaml.composer.ComposerError(None, None, f"nested deeper than {MAX_DEPTH} levels", event.start_mark)
        self._open.append(getattr(event, "anchor", None))
        try:
            return super().compose_node(parent, index)
        finally:
            self._open.pop()


class _Loader(Reader, Scanner, Parser, _Composer, _Constructor, _Resolver):
    def __init__(self, stream: str):
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        _Composer.__init__(self)
        _Constructor.__init__(self)
        _Resolver.__init__(self)


class LineMap:
    """Maps a path into the document (keys and list indices) to the 1-based line it starts on.

    Paths through an alias are not listed: they resolve to the line where the alias is used.
    """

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


def _children(node: Node) -> list[Node]:
    if isinstance(node, MappingNode):
        return [n for pair in node.value for n in pair]
    return list(node.value) if isinstance(node, SequenceNode) else []


def _check_size(root: Node, file: str) -> None:
    """Refuse documents larger than ``MAX_NODES`` or deeper than ``MAX_DEPTH`` once aliases are expanded.

    Post-order over the node graph, memoised per node: each node's expanded size and depth is computed once, however
    many aliases refer to it (the composer has already refused cycles).
    """
    size: dict[int, tuple[int, int]] = {}
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in size:
            continue
        kids = _children(node)
        if not done:
            stack.append((node, True))
            stack += [(k, False) for k in kids if id(k) not in size]
            continue
        n = 1 + sum(size[id(k)][0] for k in kids)
        d = 1 + max((size[id(k)][1] for k in kids), default=0)
        where = dict(file=file, line=node.start_mark.line + 1)
        if n > MAX_NODES:
            raise ConfigError(f"the document expands to more than {MAX_NODES} nodes (aliases used too often)", **where)
        if d > MAX_DEPTH:
            raise ConfigError(f"the document nests deeper than {MAX_DEPTH} levels once aliases are expanded", **where)
        size[id(node)] = (n, d)


def _line_map(root: Node, loader: _Loader, file: str) -> dict[Loc, int]:
    """Lines of every path, each node walked once (an alias is not followed again); keys checked on the way."""
    lines: dict[Loc, int] = {(): root.start_mark.line + 1}
    seen: set[int] = set()
    stack: list[tuple[Node, Loc]] = [(root, ())]
    while stack:
        node, loc = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, SequenceNode):
            for i, item in enumerate(node.value):
                lines[(*loc, i)] = item.start_mark.line + 1
                stack.append((item, (*loc, i)))
        elif isinstance(node, MappingNode):
            first: dict[Any, int] = {}
            for key, value in node.value:
                line = key.start_mark.line + 1
                at = dict(file=file, line=line, field=dotted(loc) or None)
                if not isinstance(key, ScalarNode):
                    raise ConfigError("a key must be a plain scalar (text or number), not a list or mapping", **at)
                if key.tag == _TAG + "merge" or (key.value == "<<" and key.style is None):
                    raise ConfigError("merge keys (<<) are not supported: write the keys out", **at)
                k = loader.construct_object(key, deep=True)
                if k in first:
                    raise ConfigError(
                        f"duplicate key {key.value!r} (lines {first[k]} and {line}): give each key once",
                        file=file,
                        line=line,
                        field=dotted((*loc, key.value)),
                    )
                first[k] = line
                path = (*loc, key.value)
                lines[path] = line
                stack.append((value, path))
    return lines


def _syntax_error(exc: yaml.YAMLError, file: str, text: str) -> ConfigError:
    if isinstance(exc, yaml.reader.ReaderError):
        line = text[: exc.position].count("\n") + 1
        return ConfigError(f"invalid character {chr(exc.character)!r} in the file ({exc.reason})", file=file, line=line)
    if not isinstance(exc, yaml.MarkedYAMLError):
        return ConfigError(f"invalid YAML: {exc}", file=file)
    mark = exc.problem_mark or exc.context_mark
    context = ""
    if exc.context and exc.context_mark is not None and exc.context_mark is not mark:
        context = f" ({exc.context} started at line {exc.context_mark.line + 1})"
    line = mark.line + 1 if mark else None
    return ConfigError(f"invalid YAML: {exc.problem or exc.context}{context}", file=file, line=line)


def _read_text(path: Path) -> str:
    """The file as text: UTF-8 (a BOM is allowed), at most ``MAX_BYTES`` (read no further: it may be a device)."""
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read the file ({exc.strerror})", file=str(path)) from exc
    if len(raw) > MAX_BYTES:
        raise ConfigError(f"file larger than {MAX_BYTES} bytes: not a configuration file", file=str(path))
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); save the file as UTF-8",
            file=str(path),
            line=line,
        ) from None


def parse_yaml(text: str, file: str) -> tuple[Any, LineMap]:
    """Parse YAML ``text`` strictly (``file`` names it in errors): the data and the line of every path."""
    loader = None
    try:
        loader = _Loader(text)
        node = loader.get_single_node()
        if node is None:
            return None, LineMap(file, {})
        _check_size(node, file)
        lines = _line_map(node, loader, file)
        return loader.construct_document(node), LineMap(file, lines)
    except yaml.YAMLError as exc:
        raise _syntax_error(exc, file, text) from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml(path: Path) -> tuple[Any, LineMap]:
    """Parse the file ``path`` strictly; every problem (encoding, size, syntax, duplicate key) is a ConfigError."""
    path = Path(path)
    return parse_yaml(_read_text(path), str(path))


def validate(model: type[M], data: Any, lines: LineMap, context: dict | None = None) -> M:
    """Validate ``data`` against ``model``; the error is located at the first problem and lists every other one,
    each with its own line and field (a typo in one key must not hide a missing one)."""
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        locs = [_data_loc(data, e["loc"], e["type"] == "missing") for e in errors]
        # the branches of a union fail together: lead with the one that got deepest into the value
        k = max((i for i, loc in enumerate(locs) if loc[: len(locs[0])] == locs[0]), key=lambda i: len(locs[i]))
        problems = [(locs[i], _problem(errors[i])) for i in [k, *(i for i in range(len(errors)) if i != k)]]
        raise lines.problems(list(dict.fromkeys(problems))) from None


def _problem(error: dict) -> str:
    """What a pydantic error says, in our words."""
    found = error.get("input")
    if error["type"] == "missing":
        return "required field is missing"
    if error["type"] == "extra_forbidden":
        return f"unknown field (not in the schema); found: {_show(found)}"
    return f"expected: {error['msg'][0].lower()}{error['msg'][1:]}; found: {_show(found)}"


def _data_loc(data: Any, loc: Sequence[str | int], missing: bool) -> Loc:
    """A pydantic location as a path into the data. Union tags (``lcm``, ``list[float]``, ``function-after[...]``)
    are not keys of the file: a name the data does not have is dropped, except the last one of a missing field."""
    out: list[str | int] = []
    for i, part in enumerate(loc):
        key = isinstance(data, dict) and part in data
        index = isinstance(data, list) and isinstance(part, int) and 0 <= part < len(data)
        if key or index:
            data = data[part]
        elif isinstance(part, str) and not (missing and i == len(loc) - 1):
            continue
        out.append(part)
    return tuple(out)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


STRICT = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)
"""The model config of every file schema: unknown fields forbidden, values strictly typed and finite.

Strict: the text ``'-2.7437'`` is not a number, ``true`` is not 1, ``1`` is not text (an int is still a float).
Finite: ``.inf`` and ``.nan`` are refused wherever a float is expected (an infinite timeout is no timeout).
"""
